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
from typing import Literal

import torch

from mem_maniskill.envs.collision import CollisionWorld
from mem_maniskill.envs.kinematics import END_LINKS, ik_seeds, ur5_kinematics
from mem_maniskill.envs.ur5 import CAMERA_LINK
from mem_maniskill.geometry.camera import look_at_pose, validate_look_at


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


@dataclass
class MotionConfig:
    """Planner settings."""

    margin: float = 0.01
    """Required clearance between the arm's spheres and any obstacle (m)."""
    max_joint_step: float = 0.05
    """Joint-space resolution of the path collision check (rad)."""
    waypoints: int = 8
    """Waypoints of a camera move's path; the PD controller tracks one per control step."""
    settle_tolerance: float = 1e-4
    """A move ends when every joint is this close to its goal (rad)..."""
    max_settle_steps: int = 30
    """... or after this many control steps holding the goal."""
    ik: Literal["analytic", "iterative"] = "analytic"
    """Closed-form IK (8 branches), or the reference: damped least squares from seeds."""
    num_seeds: int = 24
    """Iterative IK: seeds besides the current configuration."""
    broad_phase: bool = True
    """Cull sphere tests by per-link bounding spheres first (exact; False is the reference)."""

    def validate(self) -> MotionConfig:
        if self.ik not in ("analytic", "iterative"):
            raise ValueError(f"motion.ik={self.ik!r}: allowed 'analytic', 'iterative'")
        if self.max_joint_step <= 0:
            raise ValueError(f"motion.max_joint_step={self.max_joint_step}: must be > 0")
        return self


class MotionPlanner:
    """Plans collision-free joint-space moves of the UR5 (robot base at the world origin) to a
    camera pose or a pusher tool pose."""

    def __init__(self, device: str | torch.device = "cpu", config: MotionConfig | None = None):
        self.kin = {name: ur5_kinematics(str(device), name) for name in END_LINKS}
        self.cfg = (config or MotionConfig()).validate()
        self.seeds = ik_seeds(self.cfg.num_seeds, device)

    def path_collision(
        self, path: torch.Tensor, world: CollisionWorld, margin: float | None = None
    ) -> tuple[bool, str]:
        """Whether any configuration of `path` [T, 6] collides; the first obstacle's name."""
        kin = self.kin[CAMERA_LINK]
        margin = self.cfg.margin if margin is None else margin
        poses = kin.link_poses(path)
        # Base and shoulder stand on the pedestal; the upper arm (lift limited to above
        # horizontal) passes its top edge only within the conservative sphere padding.
        pedestal = torch.tensor([n == "pedestal" for n in world.names], device=path.device)
        ped_cols = pedestal[world.group]
        sel = torch.ones_like(kin.sphere_link, dtype=torch.bool)
        if self.cfg.broad_phase:
            # Only spheres whose cluster comes near an obstacle are tested one by one.
            cc, cr = kin.cluster_spheres(poses)
            near = world.within(cc, cr, margin)  # [T, C, K]
            near &= ~((kin.cluster_link <= 2)[None, :, None] & ped_cols[None, None, :])
            sel = near.any(dim=2).any(dim=0)[kin.sphere_cluster]
        centers, radii = kin._spheres_at(poses)
        if self.cfg.broad_phase:
            hit = world.within(centers[:, sel], radii[sel], margin)  # [T, S', K]
        else:
            hit = world.clearance(centers, radii) < margin
        on_base = kin.sphere_link[sel] <= 2
        hit &= ~(on_base[None, :, None] & ped_cols[None, None, :])
        if bool(hit.any()):
            k = int(torch.nonzero(hit.any(dim=0).any(dim=0))[0])
            return True, "collision:" + world.names[int(world.group[k])]
        if bool(kin.self_collision(path, broad_phase=self.cfg.broad_phase, link_poses=poses).any()):
            return True, "self_collision"
        return False, "ok"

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
        kin = self.kin[end_link]
        if self.cfg.ik == "analytic":
            sol = kin.analytic_ik(pose[None])
        else:
            sol = kin.ik(pose[None], torch.cat([current[None], self.seeds], dim=0))
        q, conv = sol.qpos[0], sol.converged[0]
        if not bool(conv.any()):
            return q[:0], "unreachable"
        q = self.nearest_equivalent(q, current, end_link)
        ok = conv & kin.within_limits(q)
        if not bool(ok.any()):
            return q[:0], "joint_limits"
        q = q[ok]
        return q[torch.argsort((q - current).abs().max(dim=-1).values)], "ok"

    def plan_to_pose(
        self, current: torch.Tensor, pose: torch.Tensor, world: CollisionWorld, end_link: str
    ) -> ArmMove:
        """Plan a collision-free straight joint path from `current` [6] to an end-link pose."""
        dev = self.kin[end_link].device
        current, pose = current.to(dev).float().view(6), pose.to(dev).float()
        candidates, reason = self.ik_candidates(current, pose, end_link)
        for goal in candidates:
            hit, reason = self.path_collision(self.dense_path(current, goal), world)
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
    ) -> ArmMove:
        """Plan a camera move to look from `position` [3] at `target` [3]."""
        dev = self.kin[CAMERA_LINK].device
        position, target = position.to(dev).float().view(1, 3), target.to(dev).float().view(1, 3)
        validate_look_at(position, target)
        return self.plan_to_pose(current, look_at_pose(position, target)[0], world, CAMERA_LINK)
