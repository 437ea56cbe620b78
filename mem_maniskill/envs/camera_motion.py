"""Moving the wrist camera: look-at pose -> UR5 IK -> collision-checked joint path.

A camera pose is a position and a look-at target (DESIGN.md section 6); the image stays
upright (camera up axis in the plane of world z). Feasible means: an IK solution within the
joint limits, and a straight joint-space path to it along which no collision sphere of the
arm, pusher or camera comes closer than `margin` to the shelf, pedestal, floor or any object,
and the arm does not hit itself. Infeasible requests are reported with a reason, never raised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from mem_maniskill.envs.collision import CollisionWorld
from mem_maniskill.envs.kinematics import UR5Kinematics, ik_seeds


def look_at_pose(position: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Camera-link poses [B, 4, 4] (x along the view ray, z up) from positions/targets [B, 3]."""
    x = target - position
    x = x / x.norm(dim=-1, keepdim=True)
    up = torch.tensor([0.0, 0.0, 1.0], device=x.device).expand_as(x)
    y = torch.cross(up, x, dim=-1)
    y = y / y.norm(dim=-1, keepdim=True)
    z = torch.cross(x, y, dim=-1)
    pose = torch.eye(4, device=x.device).repeat(x.shape[0], 1, 1)
    pose[:, :3, 0], pose[:, :3, 1], pose[:, :3, 2], pose[:, :3, 3] = x, y, z, position
    return pose


def validate_look_at(position: torch.Tensor, target: torch.Tensor) -> None:
    """Raise ValueError (naming the field) for NaN/inf, bad shapes or degenerate views."""
    for name, t in (("position", position), ("target", target)):
        if t.ndim != 2 or t.shape[-1] != 3:
            raise ValueError(f"{name}: expected shape [B, 3], got {tuple(t.shape)}")
        if not torch.isfinite(t).all():
            raise ValueError(f"{name}: contains NaN or inf")
    if position.shape != target.shape:
        raise ValueError(
            f"position {tuple(position.shape)} and target {tuple(target.shape)} differ"
        )
    ray = target - position
    dist = ray.norm(dim=-1)
    if (dist < 0.05).any():
        raise ValueError("target: must be at least 0.05 m from position")
    if ((ray[:, :2].norm(dim=-1) / dist) < 0.05).any():
        raise ValueError("target: the view ray must not be vertical (camera up is world z)")


@dataclass
class CameraMove:
    """Outcome of planning one camera move for one environment."""

    feasible: bool
    reason: str
    """'ok', 'unreachable', 'joint_limits', 'self_collision', 'collision:<obstacle>'."""
    path: torch.Tensor
    """[T, 6] joint waypoints from the current configuration to the goal (T = 1 if infeasible)."""
    camera_pose: torch.Tensor
    """[4, 4] requested camera-link pose (world)."""


@dataclass
class CameraMotionConfig:
    """Planner settings."""

    margin: float = 0.01
    """Required clearance between the arm's spheres and any obstacle (m)."""
    max_joint_step: float = 0.05
    """Joint-space resolution of the path collision check (rad)."""
    waypoints: int = 8
    """Waypoints of the returned path (what the video shows)."""
    num_seeds: int = 24
    """IK seeds besides the current configuration."""


class CameraMotionPlanner:
    """Plans collision-free camera moves of the UR5 (robot base at the world origin)."""

    def __init__(self, kin: UR5Kinematics, config: CameraMotionConfig | None = None):
        self.kin = kin
        self.cfg = config or CameraMotionConfig()
        self.seeds = ik_seeds(self.cfg.num_seeds, kin.device)

    def _path_collision(self, path: torch.Tensor, world: CollisionWorld) -> tuple[bool, str]:
        centers, radii = self.kin.spheres(path)
        clear = world.clearance(centers, radii)  # [T, S, K]
        # Base and shoulder stand on the pedestal; the upper arm (lift limited to above
        # horizontal) passes its top edge only within the conservative sphere padding.
        on_base = self.kin.sphere_link <= 2
        pedestal = torch.tensor([n == "pedestal" for n in world.names], device=clear.device)
        ped_cols = pedestal[world.group]
        clear = torch.where(on_base[None, :, None] & ped_cols[None, None, :], torch.inf, clear)
        hit = clear < self.cfg.margin
        if bool(hit.any()):
            k = int(torch.nonzero(hit.any(dim=0).any(dim=0))[0])
            return True, "collision:" + world.names[int(world.group[k])]
        if bool(self.kin.self_collision(path).any()):
            return True, "self_collision"
        return False, "ok"

    def plan(
        self,
        current: torch.Tensor,
        position: torch.Tensor,
        target: torch.Tensor,
        world: CollisionWorld,
    ) -> CameraMove:
        """Plan a move from joint config `current` [6] to look from `position` at `target`."""
        dev = self.kin.device
        position, target = position.to(dev).float().view(1, 3), target.to(dev).float().view(1, 3)
        validate_look_at(position, target)
        pose = look_at_pose(position, target)
        current = current.to(dev).float().view(6)
        seeds = torch.cat([current[None], self.seeds], dim=0)
        sol = self.kin.ik(pose, seeds)
        q, conv = sol.qpos[0], sol.converged[0]
        if not bool(conv.any()):
            return CameraMove(False, "unreachable", current[None], pose[0])
        # Express each solution as the nearest equivalent to the current configuration.
        near = current + torch.remainder(q - current + math.pi, 2 * math.pi) - math.pi
        q = torch.where(self.kin.within_limits(near)[:, None], near, q)
        ok = conv & self.kin.within_limits(q)
        if not bool(ok.any()):
            return CameraMove(False, "joint_limits", current[None], pose[0])
        order = torch.argsort((q - current).abs().max(dim=-1).values + 1e3 * (~ok))
        reason = "unreachable"
        for i in order[: int(ok.sum())].tolist():
            goal = q[i]
            steps = max(
                2, int(math.ceil(float((goal - current).abs().max()) / self.cfg.max_joint_step)) + 1
            )
            s = torch.linspace(0, 1, steps, device=dev)[:, None]
            dense = current + s * (goal - current)
            hit, reason = self._path_collision(dense, world)
            if not hit:
                s = torch.linspace(0, 1, self.cfg.waypoints, device=dev)[:, None]
                return CameraMove(True, "ok", current + s * (goal - current), pose[0])
        return CameraMove(False, reason, current[None], pose[0])
