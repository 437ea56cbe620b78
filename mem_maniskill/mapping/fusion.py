"""Classical evidential fusion: depth + labels -> voxel/cell evidence -> Beta/Dirichlet update.

The kernel has the shape of Open3D's projective integration: back-project pixels to mark the
voxels their surface points fall in as occupied, and project voxel centres into the depth
image to carve those in front of the surface as free. Semantics: the label of the top-most
observed surface point in each 2D cell. Pure torch, batched, CPU or CUDA.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.observation import Observation

_LABEL_BITS = 64  # labels are packed beside the height in one int64 key


@dataclass
class FusionConfig:
    """Sensor model of the classical update."""

    near: float = 0.07
    """Depth below this is no return (m)."""
    far: float = 1.5
    """Depth above this is no return (m)."""
    occupied_weight: float = 1.0
    """Evidence added to alpha for a voxel a surface point falls in."""
    free_weight: float = 1.0
    """Evidence added to beta for a voxel carved free."""
    semantic_weight: float = 10.0
    """Evidence added to lambda of the observed label of a 2D cell (the prior's S is 15)."""
    free_margin: float = 1.0
    """A voxel is carved only when its centre lies this many half-diagonals before the surface."""
    edge_window: int = 3
    """Carving compares against the nearest depth in this pixel window (silhouette safety)."""

    def validate(self) -> None:
        if not 0 < self.near < self.far:
            raise ValueError(f"near={self.near}, far={self.far}: need 0 < near < far")
        for name in ("occupied_weight", "free_weight", "semantic_weight", "free_margin"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}={v}: must be a finite number >= 0")
        if self.edge_window < 1 or self.edge_window % 2 == 0:
            raise ValueError(f"edge_window={self.edge_window}: must be an odd number >= 1")


@dataclass
class Evidence:
    """What one observation says about the map.

    occupied, free: [B, X, Y, Z] bool (disjoint); semantic: [B, X, Y] int64 observed label of
    the top-most surface in each cell, -1 where the cell was not seen from above or the front.
    """

    occupied: torch.Tensor
    free: torch.Tensor
    semantic: torch.Tensor


def _points_world(obs: Observation) -> torch.Tensor:
    """Back-project every pixel: [B, H*W, 3] world points."""
    b, h, w = obs.depth.shape
    dev = obs.depth.device
    v, u = torch.meshgrid(
        torch.arange(h, device=dev, dtype=torch.float32),
        torch.arange(w, device=dev, dtype=torch.float32),
        indexing="ij",
    )
    k = obs.intrinsics.float()
    d = obs.depth.float().reshape(b, -1)
    x = (u.reshape(1, -1) - k[:, 0, 2, None]) / k[:, 0, 0, None] * d
    y = (v.reshape(1, -1) - k[:, 1, 2, None]) / k[:, 1, 1, None] * d
    cam = torch.stack([x, y, d], dim=-1)
    t = obs.cam_to_world.float()
    return cam @ t[:, :3, :3].transpose(1, 2) + t[:, None, :3, 3]


def fuse(obs: Observation, grid: GridSpec, config: FusionConfig | None = None) -> Evidence:
    """Evidence of one batched observation on `grid` (no belief needed: it is a sensor model)."""
    cfg = config or FusionConfig()
    cfg.validate()
    labels = obs.labels.long()
    if labels.numel() and (labels.min() < -1):
        raise ValueError(f"labels: values must be >= -1 (ignore), got min {int(labels.min())}")
    b, h, w = obs.depth.shape
    dev = obs.depth.device
    nx, ny, nz = grid.shape
    n = grid.num_voxels

    depth = obs.depth.float()
    valid = (depth > cfg.near) & (depth < cfg.far)
    pts = _points_world(obs)
    idx, inside = grid.world_to_index(pts)
    lab = labels.reshape(b, -1)
    vflat = valid.reshape(b, -1)
    batch_off = (torch.arange(b, device=dev) * n)[:, None]

    # Occupied: voxels that object surface points fall in.
    hit = vflat & inside & (lab > 0)
    flat = batch_off + (idx[..., 0] * ny + idx[..., 1]) * nz + idx[..., 2]
    occupied = torch.zeros(b * n, dtype=torch.bool, device=dev)
    occupied[flat[hit]] = True
    occupied = occupied.view(b, nx, ny, nz)

    # Free: voxel centres projected into the image that lie clearly before the surface.
    depth_inf = torch.where(valid, depth, torch.full_like(depth, float("inf")))
    pad = cfg.edge_window // 2
    nearest = -F.max_pool2d(-depth_inf[:, None], cfg.edge_window, stride=1, padding=pad)[:, 0]
    # One matmul projects all voxel centres: [u z, v z, z] = K [R^T | -R^T t] [c; 1].
    centers = grid.centers(dev).reshape(-1, 3)
    t = obs.cam_to_world.float()
    rot_t = t[:, :3, :3].transpose(1, 2)
    extr = torch.cat([rot_t, -(rot_t @ t[:, :3, 3:])], dim=2)
    proj = obs.intrinsics.float() @ extr  # [B, 3, 4]
    uvz = torch.baddbmm(
        proj[:, None, :, 3], centers.expand(b, -1, -1), proj[:, :, :3].transpose(1, 2)
    )
    z = uvz[..., 2]
    zs = z.clamp(min=1e-6)
    u = torch.round(uvz[..., 0] / zs).long()
    v = torch.round(uvz[..., 1] / zs).long()
    in_img = (z > cfg.near) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    pix = (v.clamp(0, h - 1) * w + u.clamp(0, w - 1)) + (torch.arange(b, device=dev) * h * w)[
        :, None
    ]
    surface = nearest.reshape(-1)[pix]
    seen = valid.reshape(-1)[pix]
    margin = cfg.free_margin * grid.voxel_size * math.sqrt(3) / 2
    free = (in_img & seen & (z < surface - margin)).view(b, nx, ny, nz) & ~occupied

    # Semantics: label of the highest observed surface point per 2D cell.
    z0 = grid.origin[2]
    height = pts[..., 2] - z0
    in_xy = (idx[..., 0] >= 0) & (idx[..., 0] < nx) & (idx[..., 1] >= 0) & (idx[..., 1] < ny)
    on_object = (lab > 0) & (height >= 0) & (height < grid.extent[2])
    on_board = (lab == 0) & (height > -2 * grid.voxel_size) & (height < grid.voxel_size)
    sem_ok = vflat & in_xy & (on_object | on_board)
    key = torch.round((height + 1.0) * 1e4).long() * _LABEL_BITS + lab.clamp(min=0)
    cell = (torch.arange(b, device=dev) * nx * ny)[:, None] + idx[..., 0] * ny + idx[..., 1]
    best = torch.full((b * nx * ny,), -1, dtype=torch.long, device=dev)
    best.scatter_reduce_(0, cell[sem_ok], key[sem_ok], reduce="amax")
    semantic = torch.where(best >= 0, best % _LABEL_BITS, best).view(b, nx, ny)
    return Evidence(occupied=occupied, free=free, semantic=semantic)


def update(belief: Belief, evidence: Evidence, config: FusionConfig | None = None) -> Belief:
    """Classical conjugate update: alpha += occupied, beta += free, lambda_label += 1 (weighted)."""
    cfg = config or FusionConfig()
    if evidence.occupied.shape != belief.alpha.shape:
        raise ValueError(
            f"evidence.occupied shape {tuple(evidence.occupied.shape)} != belief "
            f"{tuple(belief.alpha.shape)}"
        )
    if int(evidence.semantic.max()) >= belief.num_classes:
        raise ValueError(
            f"evidence.semantic: label {int(evidence.semantic.max())} outside "
            f"0..{belief.num_classes - 1}"
        )
    alpha = belief.alpha + cfg.occupied_weight * evidence.occupied.float()
    beta = belief.beta + cfg.free_weight * evidence.free.float()
    seen = evidence.semantic >= 0
    lam = belief.lam.scatter_add(
        1, evidence.semantic.clamp(min=0)[:, None], cfg.semantic_weight * seen[:, None].float()
    )
    return Belief(alpha, beta, lam)
