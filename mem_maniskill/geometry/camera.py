"""Camera look-at poses: a position and a target -> the camera link's pose.

The image stays upright: the camera's up axis lies in the plane of world z, so a view ray must
not be vertical. The camera link has x along the view ray, y left and z up (SAPIEN).
"""

from __future__ import annotations

import torch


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
