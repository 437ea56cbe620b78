"""Volumetric information gain (VIG) of candidate camera views, batched in torch.

For each view, rays are cast through every `stride`-th pixel of the wrist camera, clipped to
the grid's box and sampled once per voxel length. A sample's visibility is the product of
(1 - p_occ) of the samples before it on its ray. The grid is the shelf's interior: its y-min
face is the open front (the air before it is free); a ray entering through any other face
comes through a board or wall and sees nothing. A voxel's visibility is the best over the
view's rays, and the gain is the sum over voxels of occupancy entropy times visibility
(paper Sec. III-D, after Marques et al.). `vig_reference` is a per-ray loop with the same
definition.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from mem_maniskill.envs.config import WristCamera
from mem_maniskill.mapping.grid import GridSpec


def _ray_camera() -> WristCamera:
    return WristCamera(width=320, height=240)


@dataclass
class VIGConfig:
    """Ray casting of the information gain."""

    camera: WristCamera = field(default_factory=_ray_camera)
    """The camera whose rays are cast (resolution, field of view, near plane): the wrist
    camera at the 320 x 240 the mapping episodes render at."""
    max_range: float = 1.2
    """Rays end here (m): beyond the back wall from any view of the action space."""
    stride: int = 16
    """Cast a ray through every stride-th pixel in both image directions."""
    chunk: int = 16
    """Views processed at once (memory)."""

    def validate(self, prefix: str = "") -> None:
        self.camera.validate()
        if self.max_range <= 0:
            raise ValueError(f"{prefix}max_range={self.max_range}: must be > 0")
        for name in ("stride", "chunk"):
            if getattr(self, name) < 1:
                raise ValueError(f"{prefix}{name}={getattr(self, name)}: must be >= 1")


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


def _clip_to_grid(
    origin: torch.Tensor, dirs: torch.Tensor, grid: GridSpec, cfg: VIGConfig
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(t_in, t_out, through_front) per ray: where it enters and leaves the grid's box, and
    whether it enters through the open front face (y min). Rays entering through any other
    face come through a board or wall and see nothing; a ray leaves a box once."""
    lo = torch.as_tensor(grid.origin, dtype=dirs.dtype, device=dirs.device)
    hi = lo + torch.as_tensor(grid.extent, dtype=dirs.dtype, device=dirs.device)
    inv = 1.0 / torch.where(dirs.abs() < 1e-12, torch.full_like(dirs, 1e-12), dirs)
    ta = (lo - origin[..., None, :]) * inv
    tb = (hi - origin[..., None, :]) * inv
    t_near, t_far = torch.minimum(ta, tb), torch.maximum(ta, tb)
    t_in = t_near.amax(dim=-1).clamp(min=cfg.camera.near)
    t_out = t_far.amin(dim=-1).clamp(max=cfg.max_range)
    front = (t_near[..., 1] >= t_near[..., 0]) & (t_near[..., 1] >= t_near[..., 2])
    return t_in, t_out, front & (dirs[..., 1] > 0) & (t_out > t_in)


def visibility(
    p_occ: torch.Tensor, cam_to_world: torch.Tensor, grid: GridSpec, cfg: VIGConfig
) -> torch.Tensor:
    """Per-voxel visibility [V, X, Y, Z] from each view for one occupancy map [X, Y, Z].

    Rays are clipped to the grid's box and sampled every voxel length from the entry point
    (the air in front of the shelf is free), so no sample is spent outside the map.
    """
    dev = p_occ.device
    n = grid.num_voxels
    flat = p_occ.reshape(-1)
    step = grid.voxel_size
    origin = torch.as_tensor(grid.origin, dtype=torch.float32, device=dev)
    upper = torch.as_tensor(grid.shape, dtype=torch.float32, device=dev) - 0.5
    out = []
    for c in range(0, cam_to_world.shape[0], cfg.chunk):
        pose = cam_to_world[c : c + cfg.chunk].to(dev).float()
        dirs = _ray_directions(pose, cfg)  # [v, R, 3]
        t_in, t_out, ok = _clip_to_grid(pose[:, :3, 3], dirs, grid, cfg)
        span = torch.where(ok, t_out - t_in, torch.zeros_like(t_in))
        k = torch.arange(max(1, int(torch.ceil(span.max() / step))), device=dev)
        t = t_in[..., None] + (k + 0.5) * step  # [v, R, K]
        valid = ok[..., None] & ((k + 0.5) * step <= span[..., None])
        # Sample points in voxel units; floor of the clamped coordinates, combined in float
        # (exact below 2^24 voxels) and converted to an index once.
        q = (pose[:, None, None, :3, 3] - origin) / step + dirs[:, :, None, :] * (
            t[..., None] / step
        )
        q = torch.floor(torch.minimum(q.clamp_(min=0), upper))
        lin = ((q[..., 0] * grid.shape[1] + q[..., 1]) * grid.shape[2] + q[..., 2]).long()
        p = torch.where(valid, flat[lin], torch.zeros((), device=dev))
        trans = torch.cumprod(1 - p, dim=-1)
        vis = torch.cat([torch.ones_like(trans[..., :1]), trans[..., :-1]], dim=-1)
        v = pose.shape[0]
        best = torch.zeros(v, n, device=dev)
        sel = valid.reshape(v, -1)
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
    step = grid.voxel_size
    gains = []
    for pose in cam_to_world.float():
        best: dict[tuple[int, int, int], float] = {}
        dirs = _ray_directions(pose[None], cfg)[0]
        t_in, t_out, ok = _clip_to_grid(pose[None, :3, 3], dirs[None], grid, cfg)
        for d, a, b, enter in zip(dirs, t_in[0].tolist(), t_out[0].tolist(), ok[0].tolist()):
            if not enter:
                continue  # through a board or a wall
            seen, t = 1.0, a + step / 2
            while t - a <= b - a and seen > 1e-12:
                point = pose[:3, 3] + d * t
                idx, _ = grid.world_to_index(point[None])
                key = tuple(min(max(int(i), 0), n - 1) for i, n in zip(idx[0], grid.shape))
                best[key] = max(best.get(key, 0.0), seen)
                seen *= 1 - float(p_occ[key])
                t += step
        gains.append(sum(v * float(h[k]) for k, v in best.items()))
    return torch.tensor(gains)
