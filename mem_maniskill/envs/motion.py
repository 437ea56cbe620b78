"""Arm motion: end-link pose (camera look-at or pusher tool) -> UR5 IK -> collision-checked
joint path.

IK is the UR5's closed form (8 branches, tried nearest to the current configuration first);
the damped-least-squares solver from many seeds is the reference it replaced (`ik="iterative"`).

A camera pose is a position and a look-at target (`geometry.camera.look_at_pose`). Feasible
means: an IK solution within the joint limits, and a straight joint-space path to it along
which no collision sphere of the arm, pusher or camera comes closer than `margin` to the
shelf, pedestal, floor or any object, and the arm does not hit itself. Infeasible requests are
reported with a reason, never raised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

import torch

from mem_maniskill.envs.collision import CollisionWorld
from mem_maniskill.envs.config import MotionConfig
from mem_maniskill.envs.kinematics import END_LINKS, ik_seeds, ur5_kinematics
from mem_maniskill.envs.ur5 import CAMERA_LINK
from mem_maniskill.geometry.camera import look_at_pose, validate_look_at

CollisionCheck = Literal["path", "goal"]
"""What a planned move is collision-checked at: "path", every configuration of the straight
joint path at `max_joint_step` (exact; what execution needs), or "goal", the goal
configuration alone (a training approximation: the NBV task puts the arm at its goal
kinematically, so only the verdict depends on the path; `mem bench nbv-env` reports how often
the two disagree)."""
COLLISION_CHECKS: tuple[str, ...] = get_args(CollisionCheck)


def check_collision_check(value: str, name: str = "check") -> None:
    """ValueError naming the field `name` unless `value` is a `CollisionCheck`."""
    if value not in COLLISION_CHECKS:
        raise ValueError(f"{name}={value!r}: allowed {', '.join(COLLISION_CHECKS)}")


@dataclass
class ArmMove:
    """Outcome of planning one arm move for one environment."""

    feasible: bool
    reason: str
    """'ok', 'unreachable', 'joint_limits', 'self_collision', 'collision:<obstacle>'."""
    path: torch.Tensor
    """[T, 6] joint waypoints from the current configuration to the goal (T = 1 if infeasible)."""
    goal_pose: torch.Tensor
    """[4, 4] requested end-link pose (world)."""


class MotionPlanner:
    """Plans collision-free joint-space moves of the UR5 (robot base at the world origin) to a
    camera pose or a pusher tool pose."""

    def __init__(self, device: str | torch.device = "cpu", config: MotionConfig | None = None):
        self.cfg = (config or MotionConfig()).validate()
        shoulder = self.cfg.shoulder_lift_limits
        self.kin = {name: ur5_kinematics(str(device), name, shoulder) for name in END_LINKS}
        self.seeds = ik_seeds(self.cfg, device)

    def path_collision(
        self, path: torch.Tensor, world: CollisionWorld, margin: float | None = None
    ) -> tuple[bool, str]:
        """Whether any configuration of `path` [T, 6] collides; the first obstacle's name."""
        return self.paths_collision([path], world, margin)[0]

    def paths_collision(
        self,
        paths: list[torch.Tensor],
        world: CollisionWorld,
        margin: float | None = None,
        link_poses: torch.Tensor | None = None,
        spheres: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> list[tuple[bool, str]]:
        """`path_collision` of each path [T_i, 6], all configurations checked in one batch
        (the broad phase over the whole batch is exact, so each verdict is the same).
        `link_poses`, `spheres`: those of the concatenated paths, if known."""
        if not paths:
            return []
        kin = self.kin[CAMERA_LINK]
        margin = self.cfg.margin if margin is None else margin
        q = torch.cat(paths)
        dev = q.device
        owner = torch.repeat_interleave(
            torch.arange(len(paths), device=dev), torch.tensor([len(p) for p in paths], device=dev)
        )
        poses = kin.link_poses(q) if link_poses is None else link_poses
        # Base and shoulder stand on the pedestal; the upper arm (lift limited to above
        # horizontal) passes its top edge only within the conservative sphere padding.
        pedestal = torch.tensor([n == "pedestal" for n in world.names], device=dev)
        ped_cols = pedestal[world.group]
        centers, radii = kin._spheres_at(poses) if spheres is None else spheres
        if self.cfg.broad_phase:
            # Only the spheres whose cluster comes near an obstacle in a configuration are
            # tested one by one in it.
            cc, cr = kin.cluster_spheres(poses)
            near = world.within(cc, cr, margin)  # [T, C, K]
            near &= ~((kin.cluster_link <= 2)[None, :, None] & ped_cols[None, None, :])
            t, s = torch.nonzero(near.any(dim=2)[:, kin.sphere_cluster], as_tuple=True)
            hit = world.within(centers[t, s], radii[s], margin)  # [N, K]
            hit &= ~((kin.sphere_link[s] <= 2)[:, None] & ped_cols[None, :])
            hit = _any_by(hit, t, len(q))  # [T, K]
        else:
            hit = world.clearance(centers, radii) < margin
            hit &= ~((kin.sphere_link <= 2)[None, :, None] & ped_cols[None, None, :])
            hit = hit.any(dim=1)
        per_path = _any_by(hit, owner, len(paths))  # [P, K]
        selfhit = _any_by(
            kin.self_collision(
                q, broad_phase=self.cfg.broad_phase, link_poses=poses, spheres=(centers, radii)
            )[:, None],
            owner,
            len(paths),
        )[:, 0]
        out = []
        for obstacles, self_hit in zip(per_path.cpu(), selfhit.tolist()):
            if bool(obstacles.any()):
                k = int(torch.nonzero(obstacles)[0])
                out.append((True, "collision:" + world.names[int(world.group[k])]))
            else:
                out.append((True, "self_collision") if self_hit else (False, "ok"))
        return out

    def dense_path(self, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Straight joint-space path at the collision-check resolution, [T, 6]."""
        steps = max(
            2, int(math.ceil(float((goal - start).abs().max()) / self.cfg.max_joint_step)) + 1
        )
        s = torch.linspace(0, 1, steps, device=start.device)[:, None]
        return start + s * (goal - start)

    def nearest_equivalent(self, q: torch.Tensor, ref: torch.Tensor, end_link: str) -> torch.Tensor:
        """Each solution shifted by multiples of 2 pi to lie nearest `ref`, where that keeps it
        within the joint limits."""
        near = ref + torch.remainder(q - ref + math.pi, 2 * math.pi) - math.pi
        return torch.where(self.kin[end_link].within_limits(near)[..., None], near, q)

    def ik_candidates(
        self, current: torch.Tensor, pose: torch.Tensor, end_link: str
    ) -> tuple[torch.Tensor, str]:
        """IK solutions [N, 6] for a world pose, nearest to `current` first; reason if none."""
        return self.ik_candidates_batch(current, pose[None], end_link)[0]

    def ik_candidates_batch(
        self, current: torch.Tensor, poses: torch.Tensor, end_link: str
    ) -> list[tuple[torch.Tensor, str]]:
        """`ik_candidates` of each world pose [M, 4, 4], solved in one batch."""
        kin = self.kin[end_link]
        if self.cfg.ik == "analytic":
            sol = kin.analytic_ik(poses)
        else:
            sol = kin.ik(poses, torch.cat([current[None], self.seeds], dim=0))
        out = []
        for q, conv in zip(sol.qpos, sol.converged):
            if not bool(conv.any()):
                out.append((q[:0], "unreachable"))
                continue
            q = self.nearest_equivalent(q, current, end_link)
            ok = conv & kin.within_limits(q)
            if not bool(ok.any()):
                out.append((q[:0], "joint_limits"))
                continue
            q = q[ok]
            out.append((q[torch.argsort((q - current).abs().max(dim=-1).values)], "ok"))
        return out

    def plan_to_pose(
        self,
        current: torch.Tensor,
        pose: torch.Tensor,
        world: CollisionWorld,
        end_link: str,
        check: CollisionCheck = "path",
    ) -> ArmMove:
        """Plan a collision-free straight joint path from `current` [6] to an end-link pose;
        `check` "goal" tests only the goal configuration (`CollisionCheck`)."""
        check_collision_check(check)
        dev = self.kin[end_link].device
        current, pose = current.to(dev).float().view(6), pose.to(dev).float()
        candidates, reason = self.ik_candidates(current, pose, end_link)
        for goal in candidates:
            tested = self.dense_path(current, goal) if check == "path" else goal[None]
            hit, reason = self.path_collision(tested, world)
            if not hit:
                s = torch.linspace(0, 1, self.cfg.waypoints, device=dev)[:, None]
                return ArmMove(True, "ok", current + s * (goal - current), pose)
        return ArmMove(False, reason, current[None], pose)

    def plan_look_at(
        self,
        current: torch.Tensor,
        position: torch.Tensor,
        target: torch.Tensor,
        world: CollisionWorld,
        check: CollisionCheck = "path",
    ) -> ArmMove:
        """Plan a camera move to look from `position` [3] at `target` [3]."""
        dev = self.kin[CAMERA_LINK].device
        position, target = position.to(dev).float().view(1, 3), target.to(dev).float().view(1, 3)
        validate_look_at(position, target)
        pose = look_at_pose(position, target)[0]
        return self.plan_to_pose(current, pose, world, CAMERA_LINK, check)


def _any_by(flags: torch.Tensor, owner: torch.Tensor, count: int) -> torch.Tensor:
    """[count, ...]: whether any row of `flags` [N, ...] with that owner [N] is set."""
    out = torch.zeros(count, *flags.shape[1:], device=flags.device)
    return out.index_add_(0, owner, flags.float()) > 0
