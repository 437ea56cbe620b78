"""Checks of recorded evidence against the ground truth, shared by the data tests."""

import numpy as np
import torch


def share_near(occupied: np.ndarray, gt: np.ndarray) -> float:
    """Share of the cells any view saw occupied that lie on the ground truth grown by a cell."""
    occ = torch.from_numpy(occupied.any(0))
    grown = torch.nn.functional.max_pool3d(torch.from_numpy(gt).float()[None, None], 3, 1, 1)
    return float((occ & (grown[0, 0] > 0)).sum() / occ.sum())
