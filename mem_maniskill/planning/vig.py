"""Volumetric information gain (VIG) of candidate camera views, batched in torch.

For each view, rays are cast through every `stride`-th pixel of the wrist camera, clipped to
the grid's box and sampled once per voxel length. A sample's visibility is the product of
(1 - p_occ) of the samples before it on its ray. The grid is the shelf's interior: its y-min
face is the open front (the air before it is free); a ray entering through any other face
comes through a board or wall and sees nothing. A voxel's visibility is the best over the
view's rays, and the gain is the sum over voxels of a per-voxel weight times visibility
(paper Sec. III-D, after Marques et al.). The weight is the occupancy entropy of the expected
occupancy (`"entropy"`, the paper's), or the information a new observation of the voxel
carries about its Beta belief (`"information"`, `voxel_information`): the entropy stays high
where the map is confident that a voxel is ambiguous (a soft p with much evidence, which no
view can sharpen); the information falls with the evidence.

`ViewGains` casts a view set's rays once and scores batches of maps over them (the push
selector's candidates x views x rays in one pass); `visibility` gives the dense per-voxel
maps (the two-step look-ahead), `dense_vig` the gain from them and `vig_reference` a per-ray
loop, both with the same definition.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal, get_args

import torch
import torch.nn.functional as F

from mem_maniskill.envs.config import WristCamera
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec

VoxelWeight = Literal["entropy", "information"]
VOXEL_WEIGHTS: tuple[str, ...] = get_args(VoxelWeight)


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


def voxel_information(alpha: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """Mutual information (nats) between one more Bernoulli observation of a voxel and its
    occupancy under Beta(alpha, beta): H(E[p]) - E[H(p)]. 0.193 at the prior Beta(1, 1), about
    1 / (2 (alpha + beta)) with much evidence, whatever the mean."""
    s = alpha + beta
    expected = (
        torch.digamma(s + 1)
        - (alpha / s) * torch.digamma(alpha + 1)
        - (beta / s) * torch.digamma(beta + 1)
    )
    return (entropy(alpha / s) - expected).clamp(min=0)


def gain_inputs(belief: Belief, weight: VoxelWeight) -> tuple[torch.Tensor, torch.Tensor]:
    """(p_occ, per-voxel weight), both [B, X, Y, Z], of a belief for the VIG functions."""
    p = belief.occupancy_prob()
    if weight == "entropy":
        return p, entropy(p)
    if weight == "information":
        return p, voxel_information(belief.alpha, belief.beta)
    raise ValueError(f"weight={weight!r}: allowed {', '.join(VOXEL_WEIGHTS)}")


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


@dataclass
class RayChunk:
    """The samples of the rays of a few views: sample k of ray m lies in voxel `voxel[m, k]`
    (linear index; `num_voxels` past the ray's end), ray m belongs to view `view[m]`. Only
    rays entering through the open front are kept."""

    voxel: torch.Tensor
    """[M, K] long."""
    view: torch.Tensor
    """[M] long, indices into the whole view set."""


def ray_chunks(
    cam_to_world: torch.Tensor, grid: GridSpec, cfg: VIGConfig, device: torch.device | str
) -> Iterator[RayChunk]:
    """The rays of `cfg.chunk` views at a time, clipped to the grid's box and sampled every
    voxel length from the entry point (the air in front of the shelf is free), so no sample
    is spent outside the map. Depends on the poses only, not on a map."""
    n = grid.num_voxels
    step = grid.voxel_size
    origin = torch.as_tensor(grid.origin, dtype=torch.float32, device=device)
    upper = torch.as_tensor(grid.shape, dtype=torch.float32, device=device) - 0.5
    for c in range(0, cam_to_world.shape[0], cfg.chunk):
        pose = cam_to_world[c : c + cfg.chunk].to(device).float()
        dirs = _ray_directions(pose, cfg)  # [v, R, 3]
        t_in, t_out, ok = _clip_to_grid(pose[:, :3, 3], dirs, grid, cfg)
        span = torch.where(ok, t_out - t_in, torch.zeros_like(t_in))
        k = torch.arange(max(1, int(torch.ceil(span.max() / step))), device=device)
        t = t_in[..., None] + (k + 0.5) * step  # [v, R, K]
        valid = ok[..., None] & ((k + 0.5) * step <= span[..., None])
        # Sample points in voxel units; floor of the clamped coordinates, combined in float
        # (exact below 2^24 voxels) and converted to an index once.
        q = (pose[:, None, None, :3, 3] - origin) / step + dirs[:, :, None, :] * (
            t[..., None] / step
        )
        q = torch.floor(torch.minimum(q.clamp_(min=0), upper))
        lin = ((q[..., 0] * grid.shape[1] + q[..., 1]) * grid.shape[2] + q[..., 2]).long()
        lin = torch.where(valid, lin, n)
        views = torch.arange(c, c + pose.shape[0], device=device)[:, None].expand_as(ok)
        # A ray's samples are a prefix: K shrinks to the longest kept ray's.
        keep = int(valid.sum(-1).max()) if bool(ok.any()) else 1
        yield RayChunk(lin[ok][:, : max(1, keep)], views[ok])


def _ray_visibility(p_ext: torch.Tensor, voxel: torch.Tensor) -> torch.Tensor:
    """Visibility [B, M, K] of each sample: the product of (1 - p_occ) of the samples before
    it on its ray, for maps p_ext [B, num_voxels + 1] (the last entry 0: past a ray's end)."""
    p = torch.index_select(p_ext, 1, voxel.reshape(-1)).view(-1, *voxel.shape)
    trans = torch.cumprod(1 - p, dim=-1)
    return torch.cat([torch.ones_like(trans[..., :1]), trans[..., :-1]], dim=-1)


def _pad_free(p: torch.Tensor) -> torch.Tensor:
    """[B, N] -> [B, N + 1] with a free, certain last entry (where rays have ended)."""
    return torch.cat([p, torch.zeros_like(p[:, :1])], dim=1)


def visibility(
    p_occ: torch.Tensor, cam_to_world: torch.Tensor, grid: GridSpec, cfg: VIGConfig
) -> torch.Tensor:
    """Per-voxel visibility [V, X, Y, Z] from each view for one occupancy map [X, Y, Z]: the
    best over the view's rays."""
    dev = p_occ.device
    n = grid.num_voxels
    p_ext = _pad_free(p_occ.reshape(1, -1).float())
    best = torch.zeros(cam_to_world.shape[0], n + 1, device=dev)
    for rays in ray_chunks(cam_to_world, grid, cfg, dev):
        vis = _ray_visibility(p_ext, rays.voxel)[0]
        idx = rays.view[:, None] * (n + 1) + rays.voxel
        best.view(-1).scatter_reduce_(0, idx.reshape(-1), vis.reshape(-1), reduce="amax")
    return best[:, :n].reshape(-1, *grid.shape)


def _by_length(chunks: list[RayChunk], num_voxels: int, rays: int = 4096) -> list[RayChunk]:
    """The same rays regrouped by their number of samples, `rays` per group, each group cut
    to its longest ray: a group's padding is then a few samples, not the chunk's longest."""
    width = max(r.voxel.shape[1] for r in chunks)
    voxel = torch.cat(
        [F.pad(r.voxel, (0, width - r.voxel.shape[1]), value=num_voxels) for r in chunks]
    )
    view = torch.cat([r.view for r in chunks])
    order = torch.argsort((voxel < num_voxels).sum(-1), stable=True)
    out = []
    for idx in order.split(rays):
        k = max(1, int((voxel[idx[-1]] < num_voxels).sum()))
        out.append(RayChunk(voxel[idx, :k].contiguous(), view[idx]))
    return out


@dataclass
class _GainChunk:
    """A group of rays prepared for `ViewGains`: where each sample's entropy is read (its
    voxel where it alone hits that voxel in its view, else `num_voxels`, entropy 0), and the
    samples that share a (view, voxel) slot with others, whose best visibility is taken."""

    rays: RayChunk
    alone: torch.Tensor
    """[M, K] long: the voxel of samples alone in their slot, else num_voxels."""
    shared: torch.Tensor
    """[N] long: flat positions (in [M * K]) of the samples sharing a slot."""
    shared_slot: torch.Tensor
    """[N] long: their slot among the shared slots."""


class ViewGains:
    """VIG of a fixed set of views for batches of occupancy maps.

    The rays are cast once, and each sample's (view, voxel) pair is a slot. A voxel counts
    once per view with its best visibility: most slots hold one sample, whose entropy times
    visibility adds to its view's gain directly; the few shared ones take the maximum over
    their samples first. So a batch of maps costs a gather, a cumulative product and a
    weighted sum over the samples (candidates x views x rays x samples in one tensor op per
    group of rays) instead of a dense [V, voxels] visibility map per map. Runs on the poses'
    device.
    """

    def __init__(self, cam_to_world: torch.Tensor, grid: GridSpec, cfg: VIGConfig | None = None):
        self.cfg = cfg or VIGConfig()
        if cam_to_world.ndim != 3 or cam_to_world.shape[1:] != (4, 4):
            raise ValueError(f"cam_to_world: expected [V, 4, 4], got {tuple(cam_to_world.shape)}")
        self.grid = grid
        self.num_views = cam_to_world.shape[0]
        self.device = cam_to_world.device
        n = grid.num_voxels
        chunks = _by_length(list(ray_chunks(cam_to_world, grid, self.cfg, self.device)), n)
        keys = torch.cat([(r.view[:, None] * (n + 1) + r.voxel).reshape(-1) for r in chunks])
        unique, slots = torch.unique(keys, return_inverse=True)
        count = torch.bincount(slots, minlength=len(unique))
        # Shared slots with a voxel (past a ray's end the entropy is 0), numbered compactly.
        is_shared = (count > 1) & (unique % (n + 1) < n)
        compact = torch.cumsum(is_shared, 0) - 1
        self.shared_voxel = (unique % (n + 1))[is_shared]
        self.shared_view = (unique // (n + 1))[is_shared]
        self.chunks = []
        for r, s in zip(chunks, slots.split([r.voxel.numel() for r in chunks])):
            s = s.view_as(r.voxel)
            alone = torch.where(count[s] == 1, r.voxel, n)
            pos = torch.nonzero(is_shared[s].reshape(-1)).flatten()
            self.chunks.append(_GainChunk(r, alone, pos, compact[s.reshape(-1)[pos]]))

    def __call__(
        self,
        p_occ: torch.Tensor,
        known: torch.Tensor | None = None,
        weight: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Gains [B, V] for maps p_occ [B, X, Y, Z]; `known` [B, X, Y, Z] in [0, 1] discounts
        voxels already expected to be seen (the two-step value's second view); `weight`
        [B, X, Y, Z] is the per-voxel weight (default: the entropy of p_occ)."""
        if p_occ.ndim != 4 or tuple(p_occ.shape[1:]) != self.grid.shape:
            raise ValueError(f"p_occ: expected [B, *{self.grid.shape}], got {tuple(p_occ.shape)}")
        p = p_occ.to(self.device).float().flatten(1)
        h = entropy(p) if weight is None else weight.to(self.device).float().flatten(1)
        if known is not None:
            h = h * (1 - known.to(self.device).float().flatten(1))
        p_ext, h_ext = _pad_free(p), _pad_free(h)
        b = p.shape[0]
        gains = torch.zeros(b, self.num_views, device=self.device)
        best = torch.zeros(b, len(self.shared_view), device=self.device)
        for c in self.chunks:
            vis = _ray_visibility(p_ext, c.rays.voxel)  # [B, M, K]
            w = torch.index_select(h_ext, 1, c.alone.reshape(-1)).view_as(vis)
            gains.index_add_(1, c.rays.view, (vis * w).sum(-1))
            shared = torch.index_select(vis.flatten(1), 1, c.shared)
            best.scatter_reduce_(1, c.shared_slot.expand(b, -1), shared, reduce="amax")
        weight = torch.index_select(h_ext, 1, self.shared_voxel)
        return gains.index_add_(1, self.shared_view, best * weight)


def vig(
    p_occ: torch.Tensor,
    cam_to_world: torch.Tensor,
    grid: GridSpec,
    cfg: VIGConfig | None = None,
    known: torch.Tensor | None = None,
    weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """Gains [B, V] of V views for B occupancy maps p_occ [B, X, Y, Z] (`ViewGains`; build
    one to reuse the cast rays for a fixed view set).

    `known` [B, X, Y, Z] in [0, 1] discounts voxels already expected to be seen (the
    two-step value uses the first view's visibility here); `weight` as in `ViewGains`.
    """
    if p_occ.ndim != 4:
        raise ValueError(f"p_occ: expected [B, X, Y, Z], got {tuple(p_occ.shape)}")
    return ViewGains(cam_to_world.to(p_occ.device), grid, cfg)(p_occ, known, weight)


def dense_vig(
    p_occ: torch.Tensor,
    cam_to_world: torch.Tensor,
    grid: GridSpec,
    cfg: VIGConfig,
    weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """The same gains [V] for one map [X, Y, Z] (per-voxel `weight` [X, Y, Z], default the
    entropy) from the dense visibility maps (`visibility`), one map at a time: the reference
    of `ViewGains`' batched path."""
    vis = visibility(p_occ, cam_to_world.to(p_occ.device), grid, cfg)
    h = entropy(p_occ) if weight is None else weight
    return (vis * h).flatten(1).sum(-1)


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
