"""Pictures of maps and beliefs: top-down images (back of the shelf at the top, robot side at
the bottom, x to the right), and the side-by-side video frames of rollouts."""

from __future__ import annotations

import numpy as np
import torch

from mem_maniskill.envs.catalogue import LABEL_COLORS
from mem_maniskill.mapping.belief import Belief

_PALETTE = (np.array(LABEL_COLORS) * 255).astype(np.uint8)


def _top_down(img_xy: np.ndarray) -> np.ndarray:
    """[X, Y, ...] grid array -> image rows = y (back on top), columns = x."""
    return np.flip(np.swapaxes(img_xy, 0, 1), axis=0)


def label_image(labels: torch.Tensor | np.ndarray) -> np.ndarray:
    """Semantic map [X, Y] -> RGB uint8 top-down image."""
    lab = np.asarray(labels.cpu() if isinstance(labels, torch.Tensor) else labels)
    return _top_down(_PALETTE[np.clip(lab, 0, len(_PALETTE) - 1)])


def belief_image(belief: Belief, index: int = 0) -> np.ndarray:
    """Expected semantics blended to white where semantic uncertainty u_s is high (paper Fig. 1)."""
    lab = belief.semantic_map()[index].cpu().numpy()
    u = belief.semantic_uncertainty()[index].cpu().numpy()[..., None]
    rgb = _PALETTE[lab].astype(np.float32)
    return _top_down((rgb * (1 - u) + 255 * u).astype(np.uint8))


def scalar_image(values: torch.Tensor | np.ndarray, vmax: float | None = None) -> np.ndarray:
    """A [X, Y] scalar field (e.g. uncertainty) -> RGB uint8 with the viridis colour map."""
    import matplotlib

    v = np.asarray(values.cpu() if isinstance(values, torch.Tensor) else values, dtype=np.float32)
    vmax = float(v.max()) if vmax is None else vmax
    rgba = matplotlib.colormaps["viridis"](np.clip(v / max(vmax, 1e-9), 0, 1))
    return _top_down((rgba[..., :3] * 255).astype(np.uint8))


def upscale(img: np.ndarray, height: int) -> np.ndarray:
    """Nearest-neighbour resize to `height` rows, keeping the aspect ratio."""
    h, w = img.shape[:2]
    rows = (np.arange(height) * h / height).astype(int)
    width = max(1, round(w * height / h))
    cols = (np.arange(width) * w / width).astype(int)
    return img[rows][:, cols]


def side_by_side(images: list[np.ndarray], height: int = 480) -> np.ndarray:
    """Concatenate RGB images horizontally after scaling each to `height`; width made even."""
    row = np.concatenate([upscale(np.asarray(i)[..., :3], height) for i in images], axis=1)
    if row.shape[1] % 2:
        row = row[:, :-1]
    return np.ascontiguousarray(row)
