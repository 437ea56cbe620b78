"""Swept volume of a push on the grid: the gripper body's box swept along the stroke."""

from __future__ import annotations

import torch

from mem_maniskill.mapping.grid import GridSpec


def swept_mask(
    start: tuple[float, float],
    end: tuple[float, float],
    width: float,
    z: tuple[float, float],
    grid: GridSpec,
) -> torch.Tensor:
    """[X, Y, Z] bool: voxel centres within width/2 (in x, y) of the segment start-end and
    inside the z range."""
    c = grid.centers()
    a = torch.tensor(start, dtype=torch.float32)
    b = torch.tensor(end, dtype=torch.float32)
    ab = b - a
    t = (((c[..., :2] - a) @ ab) / ab.dot(ab).clamp(min=1e-12)).clamp(0, 1)
    nearest = a + t[..., None] * ab
    close = (c[..., :2] - nearest).norm(dim=-1) <= width / 2
    return close & (c[..., 2] >= z[0]) & (c[..., 2] <= z[1])
