"""Volumetric information gain (VIG) of candidate camera views, batched in torch.

For each view, rays are cast through every `stride`-th pixel of the wrist camera and
sampled once per voxel length. A sample's visibility is the product of (1 - p_occ) of the
samples before it on its ray; outside the grid, the shelf's boards and walls are opaque and
the air in front of the shelf is free. A voxel's visibility is the best over the view's rays,
and the gain is the sum over voxels of occupancy entropy times visibility (paper Sec. III-D,
after Marques et al.). `vig_reference` is a per-ray loop with the same definition.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from mem_maniskill.envs.config import WristCamera
from mem_maniskill.mapping.grid import GridSpec


@dataclass
class VIGConfig:
    """Ray casting of the information gain."""

    camera: WristCamera = field(default_factory=WristCamera)
    """The camera whose rays are cast (resolution, field of view, near plane)."""
    max_range: float = 1.2
    """Rays end here (m): beyond the back wall from any view of the action space."""
    stride: int = 16
    """Cast a ray through every stride-th pixel in both image directions."""
    front_y: float = 0.70
    """Rays are free before this plane (the shelf's open front) and opaque outside the grid
    behind it (boards, walls)."""
    chunk: int = 16
    """Views processed at once (memory)."""


def entropy(p: torch.Tensor) -> torch.Tensor:
    """Binary entropy in nats, exactly 0 at p in {0, 1}."""
    return -(torch.special.xlogy(p, p) + torch.special.xlogy(1 - p, 1 - p))


def _ray_directions(cam_to_world: torch.Tensor, cfg: VIGConfig) -> torch.Tensor:
    """World ray directions [V, R, 3] for SAPIEN camera-link poses [V, 4, 4] (x forward, z up)."""
    cam = cfg.camera
    dev = cam_to_world.device
    us = torch.arange(cfg.stride / 2, cam.width, cfg.stride, device=dev) - cam.width / 2
    vs = torch.arange(cfg.stride / 2, cam.height, cfg.stride, device=dev) - cam.height / 2
    v, u = torch.meshgrid(vs, us, indexing="ij")
    # Camera link: x forward, y left, z up; image u to the right (-y), v down (-z).
    local = torch.stack([torch.full_like(u, cam.fy), -u, -v], dim=-1).reshape(-1, 3)
    local = local / local.norm(dim=-1, keepdim=True)
    return local @ cam_to_world[:, :3, :3].transpose(1, 2)


def _samples(grid: GridSpec, cfg: VIGConfig, device) -> torch.Tensor:
    return torch.arange(cfg.camera.near, cfg.max_range, grid.voxel_size, device=device)


def visibility(
    p_occ: torch.Tensor, cam_to_world: torch.Tensor, grid: GridSpec, cfg: VIGConfig
) -> torch.Tensor:
    """Per-voxel visibility [V, X, Y, Z] from each view for one occupancy map [X, Y, Z]."""
    dev = p_occ.device
    n = grid.num_voxels
    flat = p_occ.reshape(-1)
    t = _samples(grid, cfg, dev)
    out = []
    for c in range(0, cam_to_world.shape[0], cfg.chunk):
        pose = cam_to_world[c : c + cfg.chunk].to(dev).float()
        dirs = _ray_directions(pose, cfg)  # [v, R, 3]
        pts = pose[:, None, None, :3, 3] + dirs[:, :, None, :] * t[None, None, :, None]
        idx, inside = grid.world_to_index(pts)
        lin = (idx[..., 0] * grid.shape[1] + idx[..., 1]) * grid.shape[2] + idx[..., 2]
        p = torch.where(inside, flat[lin.clamp(0, n - 1)], (pts[..., 1] >= cfg.front_y).float())
        trans = torch.cumprod(1 - p, dim=-1)
        vis = torch.cat([torch.ones_like(trans[..., :1]), trans[..., :-1]], dim=-1)
        v = pose.shape[0]
        best = torch.zeros(v, n, device=dev)
        sel = inside.reshape(v, -1)
        rows = torch.arange(v, device=dev)[:, None].expand_as(sel)
        best.view(-1).scatter_reduce_(
            0, (rows * n + lin.reshape(v, -1))[sel], vis.reshape(v, -1)[sel], reduce="amax"
        )
        out.append(best.view(v, *grid.shape))
    return torch.cat(out)


def vig(
    p_occ: torch.Tensor,
    cam_to_world: torch.Tensor,
    grid: GridSpec,
    cfg: VIGConfig | None = None,
    known: torch.Tensor | None = None,
) -> torch.Tensor:
    """Gains [B, V] of V views for B occupancy maps p_occ [B, X, Y, Z].

    `known` [B, X, Y, Z] in [0, 1] discounts voxels already expected to be seen (the
    two-step value uses the first view's visibility here).
    """
    cfg = cfg or VIGConfig()
    if p_occ.ndim != 4:
        raise ValueError(f"p_occ: expected [B, X, Y, Z], got {tuple(p_occ.shape)}")
    if cam_to_world.ndim != 3 or cam_to_world.shape[1:] != (4, 4):
        raise ValueError(f"cam_to_world: expected [V, 4, 4], got {tuple(cam_to_world.shape)}")
    gains = []
    for b in range(p_occ.shape[0]):
        h = entropy(p_occ[b])
        if known is not None:
            h = h * (1 - known[b])
        vis = visibility(p_occ[b], cam_to_world, grid, cfg)
        gains.append((vis * h).flatten(1).sum(-1))
    return torch.stack(gains)


def vig_reference(
    p_occ: torch.Tensor, cam_to_world: torch.Tensor, grid: GridSpec, cfg: VIGConfig
) -> torch.Tensor:
    """The same gain [V] for one map [X, Y, Z], one ray and one sample at a time (slow)."""
    h = entropy(p_occ)
    t = _samples(grid, cfg, "cpu").tolist()
    gains = []
    for pose in cam_to_world:
        best: dict[tuple[int, int, int], float] = {}
        for d in _ray_directions(pose[None].float(), cfg)[0]:
            seen = 1.0
            for s in t:
                point = pose[:3, 3] + d * s
                idx, inside = grid.world_to_index(point[None])
                if bool(inside[0]):
                    key = tuple(idx[0].tolist())
                    best[key] = max(best.get(key, 0.0), seen)
                    seen *= 1 - float(p_occ[key])
                elif float(point[1]) >= cfg.front_y:
                    seen = 0.0
                if seen < 1e-12:
                    break
        gains.append(sum(v * float(h[k]) for k, v in best.items()))
    return torch.tensor(gains)
