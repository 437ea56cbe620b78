"""Physical pushes with the UR5's pusher: plan (IK + collision checks) and the tool path.

A push is a start point on the board, a direction and a length (5-25 cm), executed with the
pusher's tool point (`push_tip`, between the finger tips) at a fixed height above the board
and the gripper pointing into the shelf. The arm moves collision-free to a pre-approach pose
in front of the shelf, enters along +y to the start point (the way must be free of objects),
pushes, backs off and leaves the shelf the way it came; everything inside the shelf is
simulated physics (PD joint targets), so pushed objects slide, topple or fall for real.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from mem_maniskill.envs.collision import CollisionWorld
from mem_maniskill.envs.config import ShelfGeometry
from mem_maniskill.envs.motion import MotionPlanner
from mem_maniskill.envs.ur5 import PUSH_TIP

# Tool frame of a push: z (gripper axis) into the shelf (+y), fingers side by side along x,
# camera on top (tool -y is world +z).
_TOOL_ROTATION = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@dataclass
class PushConfig:
    """Geometry and timing of pushes."""

    tool_height: float = 0.04
    """Height of the tool point above the board (m); the gripper body clears the board."""
    min_length: float = 0.05
    max_length: float = 0.25
    via_height: float = 0.20
    """The tool descends to the pre-approach pose from this much higher (m)."""
    approach_offset: float = 0.10
    """The pre-approach pose is this far in front of the shelf's front edge (m)."""
    waypoint_spacing: float = 0.01
    """Cartesian spacing of tool waypoints (m)."""
    speed: float = 0.10
    """Tool speed inside the shelf (m/s)."""
    back_off: float = 0.03
    """Distance backed off along the push before leaving the shelf (m)."""
    settle_steps: int = 40
    """Control steps with the arm still after the stroke and at the end (objects come to rest)."""
    tool_width: float = 0.09
    """Width of the swept volume (the gripper body, m)."""
    tool_half_height: float = 0.0325
    """Half height of the gripper body around the tool point (m)."""
    approach_margin: float = 0.005
    """Clearance the arm keeps from objects while entering the shelf (m)."""


@dataclass
class PushPlan:
    """A planned push for one env: joint paths and the Cartesian stroke."""

    feasible: bool
    reason: str
    """'ok', 'unreachable', 'joint_limits', 'discontinuous', 'approach_blocked:<obstacle>',
    'collision:<obstacle>' (the arm would hit the shelf), 'self_collision'."""
    start: torch.Tensor
    end: torch.Tensor
    transit: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 6))
    """[T, 6] collision-free joint path to the pre-approach pose (executed kinematically)."""
    inside: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 6))
    """[T, 6] joint waypoints: enter, push, back off, leave (executed in physics)."""
    stroke: tuple[int, int] = (0, 0)
    """Index range of `inside` that is the push stroke."""

    def swept(self, cfg: PushConfig, shelf: ShelfGeometry) -> dict:
        """Swept volume of the gripper body along the stroke (see `swept_volume`)."""
        return swept_volume(self.start.tolist(), self.end.tolist(), cfg, shelf)


def swept_volume(start, end, cfg: PushConfig, shelf: ShelfGeometry) -> dict:
    """Swept volume of the gripper body along a stroke start -> end (x, y): start, end, width
    and z range; the push CNABU's input (`PushPredictor.predict`)."""
    z = shelf.board_z + cfg.tool_height
    return {
        "start": [float(v) for v in start],
        "end": [float(v) for v in end],
        "width": cfg.tool_width,
        "z": [z - cfg.tool_half_height, z + cfg.tool_half_height],
    }


def validate_push(
    start: torch.Tensor,
    direction: torch.Tensor,
    length: float,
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
    x0, y0, _ = shelf.interior_min
    x1, y1, _ = shelf.interior_max
    if not (x0 <= float(start[0]) <= x1 and y0 - cfg.approach_offset <= float(start[1]) <= y1):
        raise ValueError(
            f"start={start.tolist()}: must lie on the board x in [{x0}, {x1}], y <= {y1}"
        )


def _line(a: torch.Tensor, b: torch.Tensor, spacing: float) -> torch.Tensor:
    n = max(1, int(math.ceil(float((b - a).norm()) / spacing)))
    s = torch.linspace(0, 1, n + 1)[1:, None]
    return a + s * (b - a)


def plan_push(
    planner: MotionPlanner,
    current: torch.Tensor,
    start: torch.Tensor,
    direction: torch.Tensor,
    length: float,
    world: CollisionWorld,
    static: CollisionWorld,
    cfg: PushConfig,
    shelf: ShelfGeometry,
    home: torch.Tensor | None = None,
) -> PushPlan:
    """Plan one push: IK along the whole tool path, collision checks, continuity. `home`: a
    configuration to route the transit through when the direct one collides."""
    start, direction = start.float().cpu(), direction.float().cpu()
    validate_push(start, direction, float(length), cfg, shelf)
    d = direction / direction.norm()
    end = start + float(length) * d
    z = shelf.board_z + cfg.tool_height
    front = shelf.front_y - cfg.approach_offset
    pre = torch.tensor([float(start[0]), front, z])
    p_start = torch.tensor([float(start[0]), float(start[1]), z])
    p_end = torch.tensor([float(end[0]), float(end[1]), z])
    p_back = p_end - cfg.back_off * torch.cat([d, torch.zeros(1)])
    p_out = torch.tensor([float(p_back[0]), front, z])
    enter = _line(pre, p_start, cfg.waypoint_spacing)
    stroke = _line(p_start, p_end, cfg.waypoint_spacing)
    leave = torch.cat(
        [_line(p_end, p_back, cfg.waypoint_spacing), _line(p_back, p_out, cfg.waypoint_spacing)]
    )
    # Outside the shelf the tool first goes to a pose `via_height` above the pre-approach pose
    # and descends from there: a straight joint line from a camera view down to the board's
    # height can swing the gripper through the shelf's front edge.
    via = pre + torch.tensor([0.0, 0.0, cfg.via_height])
    descent = _line(via, pre, cfg.waypoint_spacing)
    points = torch.cat([via[None], descent, enter, stroke, leave])
    plan = PushPlan(False, "unreachable", start, end)

    # Cheap test first: the gripper's corridor from the front to the start must be free.
    across = torch.linspace(-cfg.tool_width / 2, cfg.tool_width / 2, 5)
    corridor = enter[:, None, :] + torch.stack([across, torch.zeros(5), torch.zeros(5)], -1)
    objects = world.without(*[n for n in world.names if n != "object"])
    if len(objects.kind) and bool(
        (objects.signed_distance(corridor.to(objects.pose.device)) < cfg.approach_margin).any()
    ):
        plan.reason = "approach_blocked:object"
        return plan

    kin = planner.kin[PUSH_TIP]
    dev = kin.device
    poses = torch.eye(4).repeat(len(points), 1, 1)
    poses[:, :3, :3] = _TOOL_ROTATION
    poses[:, :3, 3] = points
    poses = poses.to(dev)
    current = current.to(dev).float()
    candidates, reason = planner.ik_candidates(current, poses[0], PUSH_TIP)
    if len(candidates) == 0:
        plan.reason = reason
        return plan
    q_via = candidates[0]
    # Follow the tool path, each waypoint seeded by the previous solution (same IK branch).
    q_in, q = [], q_via
    for pose in poses[1:]:
        sol = kin.ik(pose[None], q[None])
        if not bool(sol.converged.all()):
            return plan
        q = planner.nearest_equivalent(sol.qpos[0], q, PUSH_TIP)[0]
        q_in.append(q)
    q_in = torch.stack(q_in)
    if not bool(kin.within_limits(q_in).all()):
        plan.reason = "joint_limits"
        return plan
    full = torch.cat([q_via[None], q_in])
    if float((full[1:] - full[:-1]).abs().max()) > 0.25:
        plan.reason = "discontinuous"
        return plan
    # full = via, descent (ending at the pre-approach pose), then the in-shelf waypoints.
    n_out = len(descent)
    transit = torch.cat([planner.dense_path(current, q_via), full[1 : n_out + 1]])
    inside = full[n_out:]
    hit, reason = planner.path_collision(transit, world)
    if hit and home is not None:
        # From some camera views the straight line clips the shelf: go through home.
        home = home.to(dev).float()
        transit = torch.cat(
            [
                planner.dense_path(current, home),
                planner.dense_path(home, q_via),
                full[1 : n_out + 1],
            ]
        )
        hit, reason = planner.path_collision(transit, world)
    if hit:
        plan.reason = reason
        return plan
    # The tool height keeps the gripper body off the board by construction; the conservative
    # spheres of its bottom face would touch it, so the board is left out inside the shelf.
    n_enter = 1 + len(enter)
    world, static = world.without("board"), static.without("board")
    hit, reason = planner.path_collision(inside[:n_enter], world, margin=cfg.approach_margin)
    if hit:
        plan.reason = "approach_blocked:" + reason.split(":")[-1]
        return plan
    hit, reason = planner.path_collision(inside, static, margin=0.0)
    if hit:
        plan.reason = reason
        return plan
    return PushPlan(True, "ok", start, end, transit, inside, (n_enter - 1, n_enter + len(stroke)))


@dataclass
class PushResult:
    """What an executed (or refused) push did in one env."""

    plan: PushPlan
    executed: bool
    displacement: torch.Tensor
    """[objects] planar displacement of each object (m)."""
    fell: list[int]
    """Objects (slot indices) that dropped below the board or left it."""
    tipped: list[int]
    """Objects whose up axis tilted more than 45 deg."""
    swept: dict

    @property
    def feasible(self) -> bool:
        return self.plan.feasible

    @property
    def reason(self) -> str:
        return self.plan.reason

    @property
    def collision(self) -> bool:
        """A collision in the paper's sense: an object fell, tipped over or left the board."""
        return bool(self.fell or self.tipped)
