"""The shelf compartment's geometry: the frame every view, grid and push is placed in."""

from __future__ import annotations

from dataclasses import dataclass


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

    @property
    def interior_min(self) -> tuple[float, float, float]:
        return (-self.width / 2, self.front_y, self.board_z)

    @property
    def interior_max(self) -> tuple[float, float, float]:
        return (self.width / 2, self.front_y + self.depth, self.board_z + self.clear_height)
