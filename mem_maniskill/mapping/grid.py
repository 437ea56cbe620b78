"""GridSpec: the voxel grid over the shelf compartment and world <-> index transforms."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch

PRESETS: dict[str, tuple[float, tuple[int, int, int]]] = {
    "paper": (0.005, (160, 80, 52)),
    "coarse": (0.01, (80, 40, 26)),
}
"""Named grids: voxel size (m) and shape (X, Y, Z) over the 0.80 x 0.40 x 0.26 m interior."""


@dataclass(frozen=True)
class GridSpec:
    """An axis-aligned voxel grid: `origin` is the min corner (m), x-major index order."""

    origin: tuple[float, float, float]
    voxel_size: float
    shape: tuple[int, int, int]

    def __post_init__(self) -> None:
        if not (np.isfinite(self.voxel_size) and self.voxel_size > 0):
            raise ValueError(f"voxel_size={self.voxel_size}: must be a positive number")
        if len(self.shape) != 3 or any(int(s) < 1 for s in self.shape):
            raise ValueError(f"shape={self.shape}: need three positive sizes (X, Y, Z)")
        if len(self.origin) != 3 or not np.all(np.isfinite(self.origin)):
            raise ValueError(f"origin={self.origin}: need three finite coordinates")

    @classmethod
    def preset(cls, name: str, origin: tuple[float, float, float]) -> GridSpec:
        """A named grid (`paper` 5 mm or `coarse` 1 cm) with its min corner at `origin`."""
        if name not in PRESETS:
            raise ValueError(f"grid preset {name!r}: allowed {sorted(PRESETS)}")
        size, shape = PRESETS[name]
        return cls(tuple(float(o) for o in origin), size, shape)

    @property
    def num_voxels(self) -> int:
        return int(np.prod(self.shape))

    @property
    def extent(self) -> tuple[float, float, float]:
        return tuple(s * self.voxel_size for s in self.shape)

    def centers(self, device: torch.device | str = "cpu") -> torch.Tensor:
        """World coordinates of all voxel centres, [X, Y, Z, 3] float32 (cached, read-only)."""
        return _centers(self, str(torch.device(device)))

    def world_to_index(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Integer voxel indices [..., 3] of world points and a mask of those inside the grid."""
        origin = torch.as_tensor(self.origin, dtype=points.dtype, device=points.device)
        idx = torch.floor((points - origin) / self.voxel_size).long()
        shape = torch.as_tensor(self.shape, device=points.device)
        inside = ((idx >= 0) & (idx < shape)).all(dim=-1)
        return idx, inside

    def index_to_world(self, idx: torch.Tensor) -> torch.Tensor:
        """World coordinates of the centres of voxel indices [..., 3]."""
        origin = torch.as_tensor(self.origin, dtype=torch.float32, device=idx.device)
        return origin + (idx.float() + 0.5) * self.voxel_size

    def to_dict(self) -> dict[str, np.ndarray]:
        """Arrays stored beside maps in .npz files (`origin`, `voxel_size`, `shape`)."""
        return {
            "origin": np.asarray(self.origin, dtype=np.float64),
            "voxel_size": np.asarray(self.voxel_size, dtype=np.float64),
            "shape": np.asarray(self.shape, dtype=np.int64),
        }

    @classmethod
    def from_dict(cls, d: dict) -> GridSpec:
        return cls(
            tuple(float(v) for v in np.asarray(d["origin"])),
            float(np.asarray(d["voxel_size"])),
            tuple(int(v) for v in np.asarray(d["shape"])),
        )


@functools.lru_cache(maxsize=8)
def _centers(grid: GridSpec, device: str) -> torch.Tensor:
    axes = [
        grid.origin[i] + (torch.arange(grid.shape[i], device=device) + 0.5) * grid.voxel_size
        for i in range(3)
    ]
    return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).float()
