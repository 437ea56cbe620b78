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


def push_overlay(
    belief: Belief,
    grid,
    candidates: list,
    chosen=None,
    stages=None,
    height: int = 320,
    front_cells: int = 12,
) -> np.ndarray:
    """Top-down belief with the push sampler's work drawn on it, [height', W, 3] uint8.

    Red dots: target locations; yellow: the best visibility corridor of each target; blue:
    the pushing sectors tried (from the occluder's centroid); grey: push candidates; green:
    the chosen push. `front_cells` rows of the area in front of the shelf are added at the
    bottom, where pushes into front objects start.
    """
    from PIL import Image, ImageDraw

    img = belief_image(belief)
    ny = img.shape[0]
    pad = np.full((front_cells, img.shape[1], 3), 235, np.uint8)
    img = np.concatenate([img, pad], axis=0)
    f = height / img.shape[0]
    canvas = Image.fromarray(upscale(img, height))
    draw = ImageDraw.Draw(canvas)

    def cell(x: float, y: float) -> tuple[float, float]:
        return ((x + 0.5) * f, (ny - y - 0.5) * f)

    def world(p) -> tuple[float, float]:
        return cell(
            (p[0] - grid.origin[0]) / grid.voxel_size - 0.5,
            (p[1] - grid.origin[1]) / grid.voxel_size - 0.5,
        )

    def arrow(push, color, width) -> None:
        a, b = world(push.start), world(push.end)
        draw.line([a, b], fill=color, width=width)
        draw.ellipse(
            [b[0] - 2 * width, b[1] - 2 * width, b[0] + 2 * width, b[1] + 2 * width],
            outline=color,
            width=width,
        )

    if stages is not None:
        for c in stages.best_corridors:
            t = cell(*c.target)
            draw.polygon(
                [t, cell(c.columns[0] - 0.5, -0.5), cell(c.columns[1] + 0.5, -0.5)],
                outline=(230, 190, 0),
                width=2,
            )
        if stages.instances is not None:
            for s in stages.sectors:
                cx, cy = np.argwhere(stages.instances == s.instance).mean(axis=0)
                r = s.reach / grid.voxel_size + 4
                for a in s.angles:
                    draw.line(
                        [cell(cx, cy), cell(cx + r * np.cos(a), cy + r * np.sin(a))],
                        fill=(40, 90, 230),
                        width=2,
                    )
        for tx, ty in stages.targets:
            x, y = cell(tx, ty)
            draw.ellipse([x - 4, y - 4, x + 4, y + 4], fill=(220, 30, 30))
    for p in candidates:
        arrow(p, (120, 120, 120), 1)
    if chosen is not None:
        arrow(chosen, (20, 170, 40), 3)
    return np.asarray(canvas)
