"""Top-down views of a belief: column maps and object instances on the (x, y) grid.

Shared by the uncertainty-informed push sampler and the rigid push prediction: both reason
about objects as connected regions of one label in occupied columns.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from mem_maniskill.mapping.belief import PRIOR_VARIANCE, Belief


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
