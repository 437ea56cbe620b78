"""Top-down views of a belief: column maps and object instances on the (x, y) grid.

Shared by the uncertainty-informed push sampler, the rigid push prediction and the push
rollout: all reason about objects as connected regions of one label in occupied columns
(`instance_boxes`: the same regions as upright boxes).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from scipy import ndimage

from mem_maniskill.mapping.belief import PRIOR_VARIANCE, Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import BOX, Primitives


def top_down_maps(belief: Belief, index: int = 0) -> dict[str, np.ndarray]:
    """[X, Y] maps: occupancy (column max), u_o (column max, / prior var), u_s, labels."""
    p = belief.occupancy_prob()[index].amax(dim=-1)
    uo = belief.occupancy_uncertainty()[index].amax(dim=-1) / PRIOR_VARIANCE
    return {
        "occupancy": p.cpu().numpy().astype(np.float64),
        "u_o": uo.clamp(0, 1).cpu().numpy().astype(np.float64),
        "u_s": belief.semantic_uncertainty()[index].cpu().numpy().astype(np.float64),
        "labels": belief.semantic_map()[index].cpu().numpy(),
    }


def object_instances(
    maps: dict[str, np.ndarray], occupied_threshold: float = 0.5, min_cells: int = 4
) -> np.ndarray:
    """[X, Y] int: connected regions of one non-background label in columns whose occupancy
    exceeds `occupied_threshold`, of at least `min_cells` cells (0 = none)."""
    occupied = maps["occupancy"] > occupied_threshold
    labels = maps["labels"]
    out = np.zeros(labels.shape, dtype=np.int64)
    n = 0
    for c in np.unique(labels[occupied]):
        if c == 0:
            continue
        regions, count = ndimage.label(occupied & (labels == c))
        for r in range(1, count + 1):
            cells = regions == r
            if cells.sum() >= min_cells:
                n += 1
                out[cells] = n
    return out


def instance_boxes(
    belief: Belief,
    grid: GridSpec,
    index: int = 0,
    occupied_threshold: float = 0.5,
    min_cells: int = 4,
) -> Primitives:
    """The map's objects as boxes: each instance of `object_instances` becomes one upright
    box (its label, yawed along the principal axis of its columns, spanning them, from the
    grid's floor to the highest voxel above `occupied_threshold` in them; instance ids
    1..N). What a robot believes stands on the board, for simulating a push on it."""
    maps = top_down_maps(belief, index)
    inst = object_instances(maps, occupied_threshold, min_cells)
    occ = (belief.occupancy_prob()[index] > occupied_threshold).cpu().numpy()
    vs, (x0, y0, z0) = grid.voxel_size, grid.origin
    rows = []
    for k in range(1, int(inst.max()) + 1):
        ij = np.argwhere(inst == k)
        xy = np.stack([x0 + (ij[:, 0] + 0.5) * vs, y0 + (ij[:, 1] + 0.5) * vs], axis=1)
        centre = xy.mean(axis=0)
        _, vecs = np.linalg.eigh(np.cov((xy - centre).T) + 1e-12 * np.eye(2))
        axis = vecs[:, -1]
        yaw = math.atan2(axis[1], axis[0])
        local = (xy - centre) @ np.stack([axis, [-axis[1], axis[0]]], axis=1)
        lo, hi = local.min(axis=0), local.max(axis=0)
        mid = centre + ((lo + hi) / 2) @ np.stack([axis, [-axis[1], axis[0]]])
        cols = occ[ij[:, 0], ij[:, 1]]  # [n, Z]
        tops = (cols.shape[1] - np.argmax(cols[:, ::-1], axis=1))[cols.any(axis=1)]
        height = vs * (np.percentile(tops, 90) if len(tops) else 1.0)
        label = int(np.bincount(maps["labels"][inst == k]).argmax())
        rows.append((mid, yaw, (*(hi - lo + vs), height), label, k))
    pose = torch.eye(4).repeat(len(rows), 1, 1)
    for r, (mid, yaw, size, _, _) in enumerate(rows):
        c, s = math.cos(yaw), math.sin(yaw)
        pose[r, :2, :2] = torch.tensor([[c, -s], [s, c]])
        pose[r, :3, 3] = torch.tensor([mid[0], mid[1], z0 + size[2] / 2])
    return Primitives(
        kind=torch.full((len(rows),), BOX, dtype=torch.int64),
        pose=pose,
        size=torch.tensor([r[2] for r in rows], dtype=torch.float32).reshape(-1, 3),
        label=torch.tensor([r[3] for r in rows], dtype=torch.int64),
        instance=torch.tensor([r[4] for r in rows], dtype=torch.int64),
    )
