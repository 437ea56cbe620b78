"""Exact ground-truth maps from object geometry and poses (not from rendering).

A voxel is occupied when its centre lies inside any primitive (box, or cylinder with its
axis along the primitive's local z). The 2D semantic map holds the label of the top-most
occupied voxel of each column (0 where the column is empty).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch

from mem_maniskill.fileio import save_atomic
from mem_maniskill.mapping.grid import GridSpec

BOX, CYLINDER = 0, 1


@dataclass
class Primitives:
    """Convex parts of the objects of one scene, in the world frame.

    kind: [P] BOX or CYLINDER; pose: [P, 4, 4] world-from-part (part centre at the origin);
    size: [P, 3] full extents (cylinder: diameter, diameter, height); label: [P] class ids;
    instance: [P] object index (parts of one object share it, starting at 1).
    """

    kind: torch.Tensor
    pose: torch.Tensor
    size: torch.Tensor
    label: torch.Tensor
    instance: torch.Tensor

    def __len__(self) -> int:
        return int(self.kind.shape[0])


@dataclass
class GroundTruth:
    """occupancy [X, Y, Z] bool, semantics [X, Y] int64, instances [X, Y] int64 (0 = none)."""

    occupancy: torch.Tensor
    semantics: torch.Tensor
    instances: torch.Tensor

    def save_npz(self, path: str | os.PathLike, grid: GridSpec) -> None:
        """Write `occupancy`, `semantics`, `instances` and the grid spec, atomically."""
        arrays = {
            "occupancy": self.occupancy,
            "semantics": self.semantics,
            "instances": self.instances,
        }
        save_atomic(
            path,
            lambda tmp: np.savez_compressed(
                tmp, **{k: v.cpu().numpy() for k, v in arrays.items()}, **grid.to_dict()
            ),
        )


def _inside(kind: int, local: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    if kind == BOX:
        return (local.abs() <= half).all(dim=-1)
    radial = local[..., 0] ** 2 + local[..., 1] ** 2
    return (radial <= half[0] ** 2) & (local[..., 2].abs() <= half[2])


def ground_truth(prims: Primitives, grid: GridSpec) -> GroundTruth:
    """Rasterise the primitives on the grid; cost scales with the primitives' bounding boxes."""
    dev = prims.pose.device
    nx, ny, nz = grid.shape
    label_vol = torch.zeros(grid.shape, dtype=torch.long, device=dev)
    inst_vol = torch.zeros(grid.shape, dtype=torch.long, device=dev)
    origin = torch.as_tensor(grid.origin, dtype=torch.float32, device=dev)
    shape = torch.as_tensor(grid.shape, device=dev)
    corners = torch.tensor(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
        dtype=torch.float32,
        device=dev,
    )
    for i in range(len(prims)):
        pose = prims.pose[i].float()
        half = prims.size[i].float() / 2
        world_corners = (corners * half) @ pose[:3, :3].T + pose[:3, 3]
        lo = torch.floor((world_corners.min(0).values - origin) / grid.voxel_size).long()
        hi = torch.floor((world_corners.max(0).values - origin) / grid.voxel_size).long() + 1
        lo, hi = lo.clamp(min=0), torch.minimum(hi, shape)
        if (hi <= lo).any():
            continue
        axes = [torch.arange(int(lo[d]), int(hi[d]), device=dev) for d in range(3)]
        ijk = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1)
        centers = grid.index_to_world(ijk)
        local = (centers - pose[:3, 3]) @ pose[:3, :3]
        mask = _inside(int(prims.kind[i]), local, half)
        sel = ijk[mask]
        label_vol[sel[:, 0], sel[:, 1], sel[:, 2]] = int(prims.label[i])
        inst_vol[sel[:, 0], sel[:, 1], sel[:, 2]] = int(prims.instance[i])
    occupancy = label_vol > 0
    z_idx = torch.arange(nz, device=dev).expand(nx, ny, nz)
    top = torch.where(occupancy, z_idx, torch.full_like(z_idx, -1)).max(dim=-1).values
    top_c = top.clamp(min=0)[..., None]
    semantics = torch.where(top >= 0, label_vol.gather(-1, top_c)[..., 0], 0)
    instances = torch.where(top >= 0, inst_vol.gather(-1, top_c)[..., 0], 0)
    return GroundTruth(occupancy, semantics, instances)


def load_ground_truth(path: str | os.PathLike) -> tuple[GroundTruth, GridSpec]:
    """Read a file written by `GroundTruth.save_npz`."""
    with np.load(path) as f:
        missing = {"occupancy", "semantics", "instances", "origin"} - set(f.files)
        if missing:
            raise ValueError(f"{path}: not a ground-truth file, missing {sorted(missing)}")
        gt = GroundTruth(*(torch.from_numpy(f[k]) for k in ("occupancy", "semantics", "instances")))
        return gt, GridSpec.from_dict(f)
