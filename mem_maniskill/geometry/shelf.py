"""The shelf compartment's geometry: the frame every view, grid and push is placed in."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class FixedViewSet:
    """The fixed view set around the compartment (`geometry.views.fixed_views`): `rows` x
    `cols` positions on an arc, each looking at three targets across the compartment."""

    radius: float = 0.45
    """Radius of the arc of positions around the compartment's centre (m)."""
    arc_deg: float = 40.0
    """The arc spans +-this around straight in (deg)."""
    heights: tuple[float, float] = (0.06, 0.26)
    """Lowest and highest camera height above the board (m)."""
    rows: int = 10
    """Camera heights."""
    cols: int = 10
    """Positions along the arc."""
    target_x: float = 0.3
    """The side targets lie at +-this fraction of the width from the centre."""
    target_height: float = 0.08
    """Height of the targets above the board (m)."""

    def validate(self) -> None:
        if self.rows < 1 or self.cols < 1:
            raise ValueError(f"shelf.views.rows={self.rows}, cols={self.cols}: must be >= 1")
        if self.radius <= 0:
            raise ValueError(f"shelf.views.radius={self.radius}: must be > 0")
        if not 0.0 <= self.arc_deg < 90.0:
            raise ValueError(f"shelf.views.arc_deg={self.arc_deg}: allowed [0, 90)")
        if not 0.0 <= self.heights[0] <= self.heights[1]:
            raise ValueError(f"shelf.views.heights={self.heights}: need 0 <= low <= high")
        if not 0.0 <= self.target_x < 0.5:
            raise ValueError(f"shelf.views.target_x={self.target_x}: allowed [0, 0.5)")
        if self.target_height < 0:
            raise ValueError(f"shelf.views.target_height={self.target_height}: must be >= 0")


@dataclass
class ShelfGeometry:
    """The shelf compartment, in the world frame (robot base at the origin, z up)."""

    width: float = 0.80
    """Clear width along x (m); the compartment is centred on x = 0."""
    depth: float = 0.40
    """Clear depth along y (m)."""
    clear_height: float = 0.26
    """Clear height between the working board and the board above (m)."""
    front_y: float = 0.70
    """y of the open front edge (m); the robot looks along +y into the shelf."""
    board_z: float = 0.0
    """z of the working board's top surface (m)."""
    thickness: float = 0.02
    """Thickness of boards and walls (m)."""
    floor_z: float = -0.70
    """z of the floor; the robot pedestal and the cabinet stand on it (m)."""
    views: FixedViewSet = field(default_factory=FixedViewSet)
    """The fixed view set around this compartment."""

    def validate(self) -> None:
        for name in ("width", "depth", "clear_height", "thickness"):
            if getattr(self, name) <= 0:
                raise ValueError(f"shelf.{name}={getattr(self, name)}: must be > 0")
        if self.front_y <= 0:
            raise ValueError(f"shelf.front_y={self.front_y}: must be > 0 (in front of the robot)")
        if not self.floor_z < self.board_z - self.thickness:
            raise ValueError(
                f"shelf.floor_z={self.floor_z}: must lie below the board "
                f"(board_z - thickness = {self.board_z - self.thickness})"
            )
        self.views.validate()

    @property
    def interior_min(self) -> tuple[float, float, float]:
        return (-self.width / 2, self.front_y, self.board_z)

    @property
    def interior_max(self) -> tuple[float, float, float]:
        return (self.width / 2, self.front_y + self.depth, self.board_z + self.clear_height)

    def off_board(self, x, y):
        """Where points (x, y) (tensors or arrays) lie outside the board's footprint."""
        return (abs(x) > self.width / 2) | (y < self.front_y) | (y > self.front_y + self.depth)
