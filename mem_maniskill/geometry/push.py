"""Push geometry: the fan of push directions, the pusher's dimensions and entry headings, and
the volume its body sweeps along a stroke.

Simulator-free (arrays in, small records out): the push samplers and the action selector use
it on the map, the envs' push planner (`envs.pushing`) on the robot. A push is a start point
on the board, a direction and a length, made with the tool point at a fixed height above the
board and the gripper's approach axis horizontal; the gripper's yaw is the entry heading
(`entry_headings`) and stays fixed through entry, stroke and exit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.mapping.swept import SweptVolume

FAN_DEG = (60.0, 300.0)
"""The paper's push directions around a target (deg, 0 = toward the robot (-y), 90 = +x,
180 = +y into the shelf): everything but the 120 deg that would push toward the robot."""

ROLLS = (0, 90)
"""Tool rolls: 0 = fingers side by side horizontally (camera on top), 90 = stacked vertically."""


@dataclass
class PushConfig:
    """Geometry and timing of pushes (gripper dimensions: Robotiq 2F-85, closed)."""

    tool_height: float = 0.06
    """Height of the tool point above the board (m)."""
    min_length: float = 0.05
    """Shortest push stroke (m)."""
    max_length: float = 0.25
    """Longest push stroke (m)."""
    via_height: float = 0.20
    """The tool descends to the pre-approach pose from this much higher (m)."""
    approach_offset: float = 0.10
    """The pre-approach pose is this far in front of the shelf's front edge (m)."""
    entry_cone_deg: tuple[float, float] = (30.0, 150.0)
    """Range of gripper yaws tried (deg, 0 = +x, 90 = +y straight into the shelf)."""
    entry_step_deg: float = 30.0
    """Step of the fallback headings from the clipped stroke heading toward +y (deg)."""
    waypoint_spacing: float = 0.01
    """Cartesian spacing of tool waypoints (m)."""
    ik_chunk: int = 8
    """Iterative IK (`MotionConfig.ik="iterative"`, the reference): waypoints solved per
    batched call, each chunk seeded by the previous one's end."""
    ik_branches: int = 3
    """Distinct IK branches at the pre-approach pose tried per heading (elbow, wrist)."""
    speed: float = 0.10
    """Tool speed inside the shelf (m/s)."""
    back_off: float = 0.03
    """Distance backed off along the push before leaving the shelf (m)."""
    settle_steps: int = 40
    """Control steps with the arm still after the stroke and at the end (objects come to rest)."""
    tool_width: float = 0.09
    """Gripper body across the fingers (m)."""
    tool_depth: float = 0.065
    """Gripper body across the fingers' plane (m)."""
    camera_reach: float = 0.065
    """How far the wrist camera's housing reaches from the gripper axis on its side (m)."""
    tool_ahead: float = 0.01
    """The finger tips reach this far ahead of the tool point (m)."""
    tool_back: float = 0.23
    """The gripper and the wrist's last link reach this far behind the tool point (m)."""
    board_clearance: float = 0.01
    """Least gap between the gripper body and the board (m)."""

    def body_z(self, roll: int) -> tuple[float, float]:
        """Height range of the gripper body around the tool point (m, relative)."""
        if roll == 0:  # fingers side by side, the camera housing on top
            return (-self.tool_depth / 2, self.camera_reach)
        return (-self.tool_width / 2, self.tool_width / 2)

    def body_across(self, roll: int) -> tuple[float, float]:
        """Extent of the body across its axis, to the right (-) and left (+) of it (m)."""
        if roll == 0:
            return (-self.tool_width / 2, self.tool_width / 2)
        return (-self.tool_depth / 2, self.camera_reach)  # the camera on the left

    def validate(self) -> None:
        """Raise ValueError naming the field for a tool that would scrape the board, an entry
        cone or step out of range, or inverted length limits."""
        lo = min(self.body_z(r)[0] for r in ROLLS)
        if self.tool_height + lo < self.board_clearance:
            raise ValueError(
                f"push.tool_height={self.tool_height}: the gripper body (down to {lo} m) must "
                f"clear the board by board_clearance={self.board_clearance} m"
            )
        a, b = self.entry_cone_deg
        if not 0.0 <= a <= 90.0 <= b <= 180.0:
            raise ValueError(
                f"push.entry_cone_deg={self.entry_cone_deg}: need 0 <= a <= 90 <= b <= 180"
            )
        if not 0.0 < self.entry_step_deg <= 90.0:
            raise ValueError(f"push.entry_step_deg={self.entry_step_deg}: allowed (0, 90]")
        if not 0.0 < self.min_length <= self.max_length:
            raise ValueError(f"push.min_length/max_length={self.min_length}/{self.max_length}")


def fan_direction(deg: float) -> np.ndarray:
    """Unit (x, y) direction of a fan angle (`FAN_DEG` convention)."""
    a = math.radians(deg - 90.0)
    return np.array([math.cos(a), math.sin(a)])


def fan_angle(direction) -> float:
    """Fan angle (deg in [0, 360)) of an (x, y) direction; inverse of `fan_direction`."""
    return (math.degrees(math.atan2(float(direction[1]), float(direction[0]))) + 90.0) % 360.0


def tool_rotation(yaw: float, roll: int) -> torch.Tensor:
    """[3, 3] tool frame: z (approach axis) horizontal at `yaw`; roll 0: gripper -y (camera
    side) up, fingers along x side by side; roll 90: gripper x up, fingers stacked."""
    z = torch.tensor([math.cos(yaw), math.sin(yaw), 0.0])
    side = torch.tensor([math.sin(yaw), -math.cos(yaw), 0.0])  # right of the axis
    up = torch.tensor([0.0, 0.0, 1.0])
    x, y = (side, -up) if roll == 0 else (up, side)
    return torch.stack([x, y, z], dim=1)


def swept_volume(
    start, end, yaw: float, roll: int, cfg: PushConfig, shelf: ShelfGeometry
) -> SweptVolume:
    """What the gripper body (at `yaw`, `roll`) sweeps along the stroke start -> end (x, y):
    the push CNABU's input (`PushPredictor.predict`)."""
    s = _point(start)
    corners = body_footprint(s, s, yaw, roll, cfg)
    z0, z1 = cfg.body_z(roll)
    z = shelf.board_z + cfg.tool_height
    return SweptVolume(
        (float(s[0]), float(s[1])),
        tuple(float(v) for v in end),
        float(yaw),
        int(roll),
        tuple((float(c[0]), float(c[1])) for c in corners),
        (z + z0, z + z1),
    )


def validate_push(
    start: torch.Tensor,
    direction: torch.Tensor,
    length: float,
    roll: int,
    cfg: PushConfig,
    shelf: ShelfGeometry,
) -> None:
    """Raise ValueError naming the field for NaN, out-of-range or degenerate push inputs."""
    for name, t in (("start", start), ("direction", direction)):
        if t.shape != (2,):
            raise ValueError(f"{name}: expected 2 values (x, y), got shape {tuple(t.shape)}")
        if not torch.isfinite(t).all():
            raise ValueError(f"{name}: contains NaN or inf")
    if float(direction.norm()) < 1e-6:
        raise ValueError("direction: must be a non-zero vector")
    if not (math.isfinite(length) and cfg.min_length <= length <= cfg.max_length):
        raise ValueError(f"length={length}: allowed {cfg.min_length}..{cfg.max_length} m")
    if roll not in ROLLS:
        raise ValueError(f"roll={roll}: allowed {ROLLS}")
    x0, y0, _ = shelf.interior_min
    x1, y1, _ = shelf.interior_max
    if not (x0 <= float(start[0]) <= x1 and y0 - cfg.approach_offset <= float(start[1]) <= y1):
        raise ValueError(
            f"start={start.tolist()}: must lie on the board x in [{x0}, {x1}], "
            f"y in [{y0 - cfg.approach_offset}, {y1}]"
        )


def entry_headings(direction: torch.Tensor, cfg: PushConfig) -> list[float]:
    """Gripper yaws (rad) tried for a stroke along `direction`, in order (see module doc)."""
    lo, hi = cfg.entry_cone_deg
    deg = math.degrees(math.atan2(float(direction[1]), float(direction[0])))
    if deg < -90.0:  # backward strokes to the left clip to the left edge of the cone
        deg += 360.0
    first = min(max(deg, lo), hi)
    out = [first]
    while abs(out[-1] - 90.0) > 1e-6:
        step = min(cfg.entry_step_deg, abs(90.0 - out[-1]))
        out.append(out[-1] + math.copysign(step, 90.0 - out[-1]))
    return [math.radians(d) for d in out]


def _point(p) -> np.ndarray:
    return np.asarray([float(v) for v in p], dtype=np.float64)


def body_footprint(rear, front, yaw: float, roll: int, cfg: PushConfig) -> np.ndarray:
    """[4, 2] counter-clockwise corners (x, y) of what the gripper body (at `yaw`, `roll`)
    covers with its tool point anywhere from `rear` to `front` along its axis: from
    `tool_back` behind `rear` to `tool_ahead` ahead of `front` (`rear` = `front`: the body's
    own footprint there)."""
    a = np.array([math.cos(yaw), math.sin(yaw)])
    left = np.array([-a[1], a[0]])
    r, lf = cfg.body_across(roll)
    back, ahead = -cfg.tool_back, cfg.tool_ahead
    ends = ((rear, back, r), (front, ahead, r), (front, ahead, lf), (rear, back, lf))
    return np.array([p + along * a + across * left for p, along, across in ends])


def outside_point(p, yaw: float, cfg: PushConfig, shelf: ShelfGeometry) -> np.ndarray:
    """Where the tool's straight line in at `yaw` through the point `p` (x, y) crosses
    `approach_offset` in front of the shelf: the pre-approach point of a push from `p`."""
    a = np.array([math.cos(yaw), math.sin(yaw)])
    q = _point(p)
    front = shelf.front_y - cfg.approach_offset
    return q - a * max(0.0, q[1] - front) / a[1]


def tool_corners(start, end, yaw: float, cfg: PushConfig, shelf: ShelfGeometry) -> np.ndarray:
    """[5, 2] the corners (x, y) of a push's tool-point path at `yaw`: the pre-approach point,
    the stroke's start and end, the point it backs off to (`back_off`), and where it leaves
    the shelf straight back along its axis (`outside_point`)."""
    s, e = _point(start), _point(end)
    d = (e - s) / max(np.linalg.norm(e - s), 1e-9)
    back = e - cfg.back_off * d
    out = (outside_point(s, yaw, cfg, shelf), s, e, back, outside_point(back, yaw, cfg, shelf))
    return np.stack(out)


def approach_corridors(
    start, end, yaw: float, roll: int, cfg: PushConfig, shelf: ShelfGeometry
) -> tuple[np.ndarray, np.ndarray]:
    """[4, 2] counter-clockwise corners (x, y) of what the gripper body (at `yaw`, `roll`)
    sweeps on its way in (from the pre-approach point to `start`) and on its way out (from
    backing off the stroke's end back out along its axis): the paths on which a push
    should touch nothing (`planning.approach.approach_clear`)."""
    pre, s, _, back, out = tool_corners(start, end, yaw, cfg, shelf)
    return body_footprint(pre, s, yaw, roll, cfg), body_footprint(out, back, yaw, roll, cfg)
