"""Ground truth helpers shared by the tests: checks of recorded evidence against it (the
data tests) and confident beliefs of hand-made objects (the post-push tests)."""

import numpy as np
import torch

from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import Primitives, ground_truth


def share_near(occupied: np.ndarray, gt: np.ndarray) -> float:
    """Share of the cells any view saw occupied that lie on the ground truth grown by a cell."""
    occ = torch.from_numpy(occupied.any(0))
    grown = torch.nn.functional.max_pool3d(torch.from_numpy(gt).float()[None, None], 3, 1, 1)
    return float((occ & (grown[0, 0] > 0)).sum() / occ.sum())


def exact_belief(prims: Primitives, grid: GridSpec, num_classes: int = 15) -> Belief:
    """A confident belief of the objects' true occupancy and top-down labels."""
    gt = ground_truth(prims, grid)
    b = Belief.prior(grid, num_classes)
    b.alpha[0] = torch.where(gt.occupancy, 40.0, 1.0)
    b.beta[0] = torch.where(gt.occupancy, 1.0, 40.0)
    b.lam[0].scatter_(0, gt.semantics[None], 80.0)
    return b
