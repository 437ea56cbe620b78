"""Physical pushes with the UR5's pusher: plan (IK + collision checks) and the tool path.

A push is a start point on the board, a direction and a length (5-25 cm), executed with the
pusher's tool point (`push_tip`, between the closed fingers' tips) at a fixed height above the
board and the gripper's approach axis horizontal. The arm moves collision-free to a
pre-approach pose in front of the shelf and enters in a straight line to the start point,
pushes, backs off and leaves the shelf the way it came in; everything inside the shelf is
simulated physics (PD joint targets), so whatever the gripper touches on the way in or during
the stroke slides, topples or falls for real.

Entry rule: the gripper's yaw is the entry heading and stays fixed through entry, stroke and
exit. The headings tried, in order, are the stroke's own heading clipped into the cone the
arm reaches (`entry_cone_deg`), then headings stepped from it toward straight in (+y); the
first with a feasible plan is taken. So a push into the shelf or obliquely sideways is made
with the fingers leading along the stroke, a sideways or backward-oblique one with the side
of the gripper as it points into the shelf at the steepest reachable angle.

Refused only for what a real controller refuses: no IK, joint limits, a discontinuous joint
path, self-collision and the arm against the shelf's boards and walls (and, outside the shelf
where the arm moves kinematically, against anything). Contact with objects is not checked.

`plan_pushes` plans many candidates of one `PushProblem` (an env's planner, arm configuration,
obstacles, tool and shelf) as one batch, in phases (tool paths, IK of all via poses and all
tool paths, joint paths, in-shelf checks, transits), heading by heading and branch by branch
so that no more is checked than one at a time would; each plan is the one `plan_push` gives
the candidate alone. Runs on the planner's device. The push's geometry (fan, entry headings,
swept volume, `PushConfig`) is simulator-free in `geometry.push`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch

from mem_maniskill.envs.collision import CollisionWorld
from mem_maniskill.envs.kinematics import LINKS, IKResult
from mem_maniskill.envs.motion import MotionPlanner
from mem_maniskill.envs.ur5 import PUSH_TIP
from mem_maniskill.geometry.push import (
    PushConfig,
    entry_headings,
    outside_point,
    swept_volume,
    tool_rotation,
    validate_push,
)
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.mapping.swept import SweptVolume

PUSH_MECHANICS = 3
"""Version of the push mechanics (2: angled entries, contact is physics, 6 cm tool height;
3: cans collide as convex prisms, `shelf_scene.CYLINDER_MESH`);
datasets of pushes record it so that pushes of different mechanics are never mixed."""


@dataclass
class PushPlan:
    """A planned push for one env: joint paths and the Cartesian stroke."""

    feasible: bool
    reason: str
    """'ok', 'unreachable', 'joint_limits', 'discontinuous', 'collision:<obstacle>' (the arm
    would hit the shelf, or anything outside it), 'self_collision'."""
    start: torch.Tensor
    end: torch.Tensor
    heading: float = math.pi / 2
    """Gripper yaw (rad) through entry, stroke and exit."""
    roll: int = 0
    entry: torch.Tensor = field(default_factory=lambda: torch.zeros(2))
    """(x, y) of the pre-approach pose the tool enters from."""
    transit: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 6))
    """[T, 6] collision-free joint path to the pre-approach pose (executed kinematically)."""
    inside: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 6))
    """[T, 6] joint waypoints: enter, push, back off, leave (executed in physics)."""
    stroke: tuple[int, int] = (0, 0)
    """Index range of `inside` that is the push stroke."""

    def swept(self, cfg: PushConfig, shelf: ShelfGeometry) -> SweptVolume:
        """Swept volume of the gripper body along the stroke (see `swept_volume`)."""
        return swept_volume(
            self.start.tolist(), self.end.tolist(), self.heading, self.roll, cfg, shelf
        )


def _line(a: torch.Tensor, b: torch.Tensor, spacing: float) -> torch.Tensor:
    n = max(1, int(math.ceil(float((b - a).norm()) / spacing)))
    s = torch.linspace(0, 1, n + 1)[1:, None]
    return a + s * (b - a)


@dataclass
class _ToolPath:
    """Tool points of one push: via, descent (to the pre-approach pose), enter, stroke, leave."""

    points: torch.Tensor
    entry: torch.Tensor
    n_descent: int
    n_enter: int
    n_stroke: int


def _tool_path(
    start: torch.Tensor, end: torch.Tensor, yaw: float, cfg: PushConfig, shelf: ShelfGeometry
) -> _ToolPath:
    """The tool enters along its axis from `approach_offset` in front of the shelf, and
    leaves backwards along it after backing off the stroke."""
    z = shelf.board_z + cfg.tool_height

    def outside(p: torch.Tensor) -> torch.Tensor:  # back along the axis to the approach line
        return torch.as_tensor(outside_point(p, yaw, cfg, shelf), dtype=p.dtype)

    d = (end - start) / (end - start).norm()
    back = end - cfg.back_off * d
    pre = outside(start)

    def p3(p: torch.Tensor) -> torch.Tensor:
        return torch.tensor([float(p[0]), float(p[1]), z])

    enter = _line(p3(pre), p3(start), cfg.waypoint_spacing)
    stroke = _line(p3(start), p3(end), cfg.waypoint_spacing)
    leave = torch.cat(
        [
            _line(p3(end), p3(back), cfg.waypoint_spacing),
            _line(p3(back), p3(outside(back)), cfg.waypoint_spacing),
        ]
    )
    # Outside the shelf the tool first goes to a pose `via_height` above the pre-approach pose
    # and descends from there: a straight joint line from a camera view down to the board's
    # height can swing the gripper through the shelf's front edge.
    via = p3(pre) + torch.tensor([0.0, 0.0, cfg.via_height])
    descent = _line(via, p3(pre), cfg.waypoint_spacing)
    points = torch.cat([via[None], descent, enter, stroke, leave])
    return _ToolPath(points, pre, len(descent), len(enter), len(stroke))


def _follow(
    planner: MotionPlanner, q0: torch.Tensor, poses: torch.Tensor, chunk: int
) -> torch.Tensor | None:
    """Reference (`MotionConfig.ik="iterative"`): joint solutions [T, 6] along tool poses
    [T, 4, 4] from q0 by damped least squares, chunks of waypoints solved as one batch seeded
    by the last solution; None where IK fails."""
    kin = planner.kin[PUSH_TIP]
    out, q = [], q0
    for k in range(0, len(poses), chunk):
        sol = kin.ik(poses[k : k + chunk], q[None])
        if not bool(sol.converged.all()):
            return None
        qs = planner.nearest_equivalent(sol.qpos[:, 0], q[None].expand(len(sol.qpos), 6), PUSH_TIP)
        out.append(qs)
        q = qs[-1]
    return torch.cat(out)


def _track(
    planner: MotionPlanner, q0: torch.Tensor, poses: torch.Tensor, sol: IKResult
) -> torch.Tensor | None:
    """Joint solutions [T, 6] along tool poses [T, 4, 4] from q0, given their closed-form
    solutions `sol` ([T, 8] branches): at each waypoint the converged branch nearest the
    previous solution (modulo a turn; the branch index alone changes where the wrist passes
    q5 = 0). Where none lies within `MotionConfig.max_waypoint_jump` (next to the wrist
    singularity the closed form loses the branch), that waypoint is solved iteratively from
    the previous one, as `_follow` does. Unwrapped to follow q0 where that keeps the joint
    limits; None where a waypoint has no solution."""
    q, ok = sol.qpos, sol.converged
    inf = torch.tensor(math.inf, device=q.device)
    gap = _turn(q[1:, :, None] - q[:-1, None, :]).abs().amax(-1)  # [T-1, now, before]
    gap = torch.where(ok[1:, :, None], gap, inf)
    step, nearest = (v.tolist() for v in gap.min(dim=1))  # [T-1][before]
    kin, jump = planner.kin[PUSH_TIP], planner.cfg.max_waypoint_jump
    chosen, branch, prev = [], -1, q0
    for t in range(len(q)):
        if branch >= 0 and step[t - 1][branch] <= jump:
            branch = nearest[t - 1][branch]
        else:  # from q0 or an iterative solution: the nearest of all branches
            d = torch.where(ok[t], _turn(q[t] - prev).abs().amax(-1), inf)
            branch = int(d.argmin()) if float(d.min()) <= jump else -1
        if branch >= 0:
            prev = q[t, branch]
        else:
            it = kin.ik(poses[t : t + 1], prev[None])
            if not bool(it.converged.all()):
                return None
            prev = it.qpos[0, 0]
        chosen.append(prev)
    wrapped = torch.stack(chosen)
    unwrapped = q0 + torch.cumsum(_turn(torch.diff(torch.cat([q0[None], wrapped]), dim=0)), 0)
    keep = kin.within_limits(unwrapped)
    return torch.where(keep[:, None], unwrapped, wrapped)


def _body_outside(
    points: torch.Tensor, yaw: float, roll: int, cfg: PushConfig, shelf: ShelfGeometry
) -> str | None:
    """The wall the gripper body's footprint crosses at some in-shelf tool point [T, 3]
    (left_wall, right_wall, back_wall), else None. Exact box geometry, so it refuses only
    what the (more conservative) sphere check refuses too."""
    corners = torch.tensor(swept_volume((0.0, 0.0), (0.0, 0.0), yaw, roll, cfg, shelf).footprint)
    c = points[:, None, :2] + corners[None].float()
    inside = c[..., 1] > shelf.front_y
    for name, bad in (
        ("left_wall", c[..., 0] < -shelf.width / 2),
        ("right_wall", c[..., 0] > shelf.width / 2),
        ("back_wall", c[..., 1] > shelf.front_y + shelf.depth),
    ):
        if bool((bad & inside).any()):
            return name
    return None


def _branches(candidates: torch.Tensor, count: int) -> list[torch.Tensor]:
    """Up to `count` IK solutions that differ in some joint by more than 0.3 rad modulo a
    turn (distinct branches: elbow, wrist), nearest first."""
    out: list[torch.Tensor] = []
    for q in candidates:
        if all(float(_turn(q - o).abs().max()) > 0.3 for o in out):
            out.append(q)
            if len(out) == count:
                break
    return out


def _turn(dq: torch.Tensor) -> torch.Tensor:
    return torch.remainder(dq + math.pi, 2 * math.pi) - math.pi


@dataclass(frozen=True)
class PushProblem:
    """Where the pushes of one env are planned from: the planner, the arm's configuration,
    the obstacles, the tool and the shelf. What varies between candidates (start, direction,
    length) is passed beside it."""

    planner: MotionPlanner
    current: torch.Tensor
    """[6] joint configuration the arm starts from."""
    world: CollisionWorld
    """Everything the arm must not touch outside the shelf (shelf, pedestal, floor, objects)."""
    static: CollisionWorld
    """The shelf's boards and walls (and pedestal, floor): what the arm must not touch inside."""
    cfg: PushConfig
    shelf: ShelfGeometry
    home: torch.Tensor | None = None
    """A configuration [6] to route the transit through where the direct one collides."""
    roll: int = 0
    """Tool roll of every candidate (`geometry.push.ROLLS`)."""

    @property
    def device(self) -> torch.device:
        """The planner's device: the paths and checks run there."""
        return self.planner.kin[PUSH_TIP].device


@dataclass
class _Detour:
    """The transit's detour through `home`: its first leg (current -> home) is the same for
    every heading and branch of a push, so it is checked once, when first needed."""

    home: torch.Tensor
    leg: torch.Tensor | None = None
    free: bool = False

    def first_leg(
        self, planner: MotionPlanner, current: torch.Tensor, world: CollisionWorld
    ) -> torch.Tensor:
        if self.leg is None:
            self.leg = planner.dense_path(current, self.home.to(current.device).float())
            self.free = not planner.path_collision(self.leg, world)[0]
        return self.leg


@dataclass
class _Heading:
    """One candidate push at one entry heading: its tool path, poses and plan so far."""

    path: _ToolPath
    poses: torch.Tensor
    """[T, 4, 4] tool poses (the via pose first) on the planner's device."""
    plan: PushPlan
    refused: bool
    """Refused before IK (the gripper would cut a wall)."""


@dataclass
class _Branch:
    """One IK branch of a heading and its verdict; the first failed check names `reason`."""

    heading: int
    """Index of its heading among those planned together."""
    q_via: torch.Tensor
    reason: str = "ok"
    full: torch.Tensor | None = None
    """[T, 6] joint path from the via pose to the end of the tool path."""
    transit: torch.Tensor | None = None


def _headings(
    problem: PushProblem, start: list[torch.Tensor], end: list[torch.Tensor], yaws: list[float]
) -> list[_Heading]:
    """The tool path and poses of each candidate at its heading; the plan starts as
    'unreachable', refused at once where the gripper body would cut a wall."""
    cfg, shelf, roll = problem.cfg, problem.shelf, problem.roll
    out = []
    for s, e, yaw in zip(start, end, yaws):
        path = _tool_path(s, e, yaw, cfg, shelf)
        plan = PushPlan(False, "unreachable", s, e, yaw, roll, path.entry)
        poses = torch.eye(4).repeat(len(path.points), 1, 1)
        poses[:, :3, :3] = tool_rotation(yaw, roll)
        poses[:, :3, 3] = path.points
        wall = _body_outside(path.points[1 + path.n_descent :], yaw, roll, cfg, shelf)
        if wall is not None:  # the gripper itself would cut the wall: no need for IK
            plan.reason = "collision:" + wall
        out.append(_Heading(path, poses.to(problem.device), plan, wall is not None))
    return out


def _via_branches(problem: PushProblem, heads: list[_Heading]) -> list[list[torch.Tensor]]:
    """Up to `ik_branches` IK branches at each heading's via pose, nearest first, solved as
    one batch; a heading without any gets the refusal ('unreachable', 'joint_limits')."""
    if not heads:
        return []
    via = torch.stack([h.poses[0] for h in heads])
    out = []
    solved = problem.planner.ik_candidates_batch(problem.current, via, PUSH_TIP)
    for h, (candidates, reason) in zip(heads, solved):
        if len(candidates) == 0:
            h.plan.reason = reason
        out.append(_branches(candidates, problem.cfg.ik_branches))
    return out


def _path_solutions(planner: MotionPlanner, heads: list[_Heading]) -> list[IKResult | None]:
    """Closed-form solutions of each heading's tool path (after the via pose), all paths in
    one batch (None each for the iterative reference, which follows a branch instead)."""
    if planner.cfg.ik != "analytic" or not heads:
        return [None] * len(heads)
    # The iterative reference's tolerances (1 mm, 0.01 rad): next to the wrist singularity
    # (q5 = 0) the float32 poses pin q4 and q6 down only to about 1e-4 rad.
    sol = planner.kin[PUSH_TIP].analytic_ik(torch.cat([h.poses[1:] for h in heads]), tol=1e-3)
    parts = [
        t.split([len(h.poses) - 1 for h in heads])
        for t in (sol.qpos, sol.pos_error, sol.rot_error, sol.converged)
    ]
    return [IKResult(*p) for p in zip(*parts)]


def _joint_path(
    problem: PushProblem, branch: _Branch, poses: torch.Tensor, sol: IKResult | None
) -> _Branch:
    """The branch's joint path along `poses[1:]`, tracked through their closed-form
    solutions `sol` (None: by the iterative reference), checked for limits and continuity."""
    planner = problem.planner
    kin = planner.kin[PUSH_TIP]
    q_via = branch.q_via
    if sol is None:
        q_in = _follow(planner, q_via, poses[1:], problem.cfg.ik_chunk)
    else:
        q_in = _track(planner, q_via, poses[1:], sol)
    if q_in is None:
        branch.reason = "unreachable"
    elif not bool(kin.within_limits(q_in).all()):
        branch.reason = "joint_limits"
    else:
        full = torch.cat([q_via[None], q_in])
        if float((full[1:] - full[:-1]).abs().max()) > planner.cfg.max_waypoint_jump:
            branch.reason = "discontinuous"
        else:
            branch.full = full
    return branch


def _inside_checks(problem: PushProblem, heads: list[_Heading], branches: list[_Branch]) -> None:
    """The in-shelf paths of the branches still ok, in one batch: against the shelf's boards
    and walls, and the arm against itself. The gripper body clears the board by the tool
    height (`PushConfig.validate`); its conservative spheres would touch it, so only the
    other links are checked against it."""
    live = [b for b in branches if b.reason == "ok"]
    if not live:
        return
    planner, static = problem.planner, problem.static
    inside = [b.full[heads[b.heading].path.n_descent :] for b in live]
    kin = planner.kin[PUSH_TIP]
    poses = kin.link_poses(torch.cat(inside))
    centers, radii = kin._spheres_at(poses)
    walls = static.without("board")
    verdicts = planner.paths_collision(inside, walls, 0.0, poses, (centers, radii))
    board = static.without(*[n for n in static.names if n != "board"])
    arm = kin.sphere_link != LINKS.index("gripper")
    low = (board.clearance(centers[:, arm], radii[arm]) < 0.0).flatten(1).any(dim=1)
    on_board = [bool(x.any()) for x in low.split([len(q) for q in inside])]
    for b, (hit, reason), touches in zip(live, verdicts, on_board):
        if hit:
            b.reason = reason
        elif touches:
            b.reason = "collision:board"


def _transits(
    problem: PushProblem, heads: list[_Heading], branches: list[_Branch], home: _Detour | None
) -> None:
    """Collision-free joint paths current -> via -> pre-approach pose for the branches still
    ok (checked against everything, in one batch: they are executed kinematically), through
    `home` where the direct one collides."""
    planner, current, world = problem.planner, problem.current, problem.world
    live = [b for b in branches if b.reason == "ok"]
    descent = [b.full[1 : heads[b.heading].path.n_descent + 1] for b in live]
    direct = [torch.cat([planner.dense_path(current, b.q_via), d]) for b, d in zip(live, descent)]
    retry = []
    for k, (b, path, (hit, reason)) in enumerate(
        zip(live, direct, planner.paths_collision(direct, world))
    ):
        b.transit, b.reason = (None, reason) if hit else (path, "ok")
        if hit and home is not None:
            retry.append(k)
    if not retry:
        return
    # From some camera views the straight line clips the shelf: go through home.
    first = home.first_leg(planner, current, world)
    start = home.home.to(current.device).float()
    rest = [torch.cat([planner.dense_path(start, live[k].q_via), descent[k]]) for k in retry]
    # A free first leg adds no hit: the verdict (and first obstacle) is the rest's.
    checked = rest if home.free else [torch.cat([first, r]) for r in rest]
    for k, r, (hit, reason) in zip(retry, rest, planner.paths_collision(checked, world)):
        live[k].transit, live[k].reason = (None, reason) if hit else (torch.cat([first, r]), "ok")


def _plan_headings(
    problem: PushProblem,
    start: list[torch.Tensor],
    end: list[torch.Tensor],
    yaws: list[float],
    home: _Detour | None,
) -> list[PushPlan]:
    """Plan candidates, each at one heading, as one batch: tool paths and IK of all, then
    branch by branch (nearest first) the joint paths, in-shelf checks and transits of the
    headings still without a feasible plan. A heading takes its first branch that passes
    every check, else its first branch's refusal."""
    heads = _headings(problem, start, end, yaws)
    live = [h for h in heads if not h.refused]
    tried = _via_branches(problem, live)
    sols = _path_solutions(problem.planner, live)
    for r in range(problem.cfg.ik_branches):
        todo = [k for k, h in enumerate(live) if not h.plan.feasible and r < len(tried[k])]
        branches = [
            _joint_path(problem, _Branch(k, tried[k][r]), live[k].poses, sols[k]) for k in todo
        ]
        _inside_checks(problem, live, branches)
        _transits(problem, live, branches, home)
        for b in branches:
            h = live[b.heading]
            if b.reason == "ok":
                n_enter = 1 + h.path.n_enter
                h.plan.feasible, h.plan.reason = True, "ok"
                h.plan.transit, h.plan.inside = b.transit, b.full[h.path.n_descent :]
                h.plan.stroke = (n_enter - 1, n_enter + h.path.n_stroke)
            elif r == 0:
                h.plan.reason = b.reason
    return [h.plan for h in heads]


def plan_pushes(
    problem: PushProblem,
    start: list[torch.Tensor],
    direction: list[torch.Tensor],
    length: list[float],
) -> list[PushPlan]:
    """Plan P pushes (starts and directions [2], lengths) of one `problem`, each as
    `plan_push` would: heading by heading (`entry_headings`), the candidates still without a
    feasible plan are planned as one batch; the first feasible heading wins, else the first
    heading's refusal. Runs on the planner's device."""
    cfg = problem.cfg
    cfg.validate()
    start = [s.float().cpu() for s in start]
    direction = [d.float().cpu() for d in direction]
    for s, d, n in zip(start, direction, length, strict=True):
        validate_push(s, d, float(n), problem.roll, cfg, problem.shelf)
    unit = [d / d.norm() for d in direction]
    end = [s + float(n) * d for s, d, n in zip(start, unit, length)]
    problem = replace(problem, current=problem.current.to(problem.device).float())
    detour = None if problem.home is None else _Detour(problem.home)
    headings = [entry_headings(d, cfg) for d in unit]
    plans: list[PushPlan | None] = [None] * len(unit)
    first: list[PushPlan | None] = [None] * len(unit)
    for h in range(max((len(y) for y in headings), default=0)):
        todo = [i for i, y in enumerate(headings) if plans[i] is None and h < len(y)]
        done = _plan_headings(
            problem,
            [start[i] for i in todo],
            [end[i] for i in todo],
            [headings[i][h] for i in todo],
            detour,
        )
        for i, plan in zip(todo, done):
            plans[i] = plan if plan.feasible else None
            first[i] = first[i] or plan
    return [p or f for p, f in zip(plans, first)]


def plan_push(
    problem: PushProblem, start: torch.Tensor, direction: torch.Tensor, length: float
) -> PushPlan:
    """Plan one push: the entry headings of `entry_headings` in order, the first feasible
    wins (else the first heading's refusal). IK along the whole tool path (closed form, one
    batch per heading; `MotionConfig.ik="iterative"`: the damped-least-squares reference),
    collision checks against the shelf, continuity; the transit goes through
    `problem.home` where the direct one collides (`plan_pushes` of one candidate)."""
    return plan_pushes(problem, [start], [direction], [float(length)])[0]


@dataclass
class PushResult:
    """What an executed (or refused) push did in one env."""

    plan: PushPlan
    executed: bool
    displacement: torch.Tensor
    """[objects] planar displacement of each object (m): the entry's contacts included."""
    fell: list[int]
    """Objects (slot indices) that dropped below the board or left it."""
    tipped: list[int]
    """Objects whose up axis tilted more than 45 deg."""
    swept: SweptVolume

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
