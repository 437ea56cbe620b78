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


class _Canvas:
    """A top-down image with `front_cells` rows of the area in front of the shelf added at
    the bottom (where pushes into front objects start), to draw grid cells and world points."""

    def __init__(self, img: np.ndarray, grid, height: int, front_cells: int = 12):
        from PIL import Image, ImageDraw

        self.ny = img.shape[0]
        pad = np.full((front_cells, img.shape[1], 3), 235, np.uint8)
        img = np.concatenate([img, pad], axis=0)
        self.f = height / img.shape[0]
        self.grid = grid
        self.image = Image.fromarray(upscale(img, height))
        self.draw = ImageDraw.Draw(self.image)

    def cell(self, x: float, y: float) -> tuple[float, float]:
        return ((x + 0.5) * self.f, (self.ny - y - 0.5) * self.f)

    def world(self, p) -> tuple[float, float]:
        g = self.grid
        return self.cell(
            (p[0] - g.origin[0]) / g.voxel_size - 0.5, (p[1] - g.origin[1]) / g.voxel_size - 0.5
        )

    def arrow(self, push, color, width: int) -> None:
        a, b = self.world(push.start), self.world(push.end)
        self.draw.line([a, b], fill=color, width=width)
        r = 2 * width
        self.draw.ellipse([b[0] - r, b[1] - r, b[0] + r, b[1] + r], outline=color, width=width)

    def targets(self, stages) -> None:
        for tx, ty in stages.targets:
            x, y = self.cell(tx, ty)
            self.draw.ellipse([x - 4, y - 4, x + 4, y + 4], fill=(220, 30, 30))

    def corridors(self, stages) -> None:
        for c in stages.best_corridors:
            t = self.cell(*c.target)
            corners = [self.cell(c.columns[0] - 0.5, -0.5), self.cell(c.columns[1] + 0.5, -0.5)]
            self.draw.polygon([t, *corners], outline=(230, 190, 0), width=2)

    def sectors(self, stages) -> None:
        for s in stages.sectors:
            cx, cy = np.argwhere(stages.instances == s.instance).mean(axis=0)
            r = s.reach / self.grid.voxel_size + 4
            for a in s.angles:
                end = self.cell(cx + r * np.cos(a), cy + r * np.sin(a))
                self.draw.line([self.cell(cx, cy), end], fill=(40, 90, 230), width=2)

    def array(self) -> np.ndarray:
        return np.asarray(self.image)


def push_overlay(
    belief: Belief, grid, candidates: list, chosen=None, stages=None, height: int = 320
) -> np.ndarray:
    """Top-down belief with the push sampler's work drawn on it, [height, W, 3] uint8.

    Red dots: target locations; yellow: the best visibility corridor of each target; blue:
    the pushing sectors tried (from the occluder's centroid); grey: push candidates; green:
    the chosen push.
    """
    c = _Canvas(belief_image(belief), grid, height)
    if stages is not None:
        c.corridors(stages)
        c.sectors(stages)
        c.targets(stages)
    for p in candidates:
        c.arrow(p, (120, 120, 120), 1)
    if chosen is not None:
        c.arrow(chosen, (20, 170, 40), 3)
    return c.array()


def hidden_image(
    semantics: torch.Tensor | np.ndarray, hidden: torch.Tensor | np.ndarray
) -> np.ndarray:
    """True semantics [X, Y] on a light board, the hidden object cells (no fixed view sees
    them) dark."""
    img = label_image(semantics).astype(np.float32)
    sem = np.asarray(semantics.cpu() if isinstance(semantics, torch.Tensor) else semantics)
    img[_top_down(sem == 0)] = 235.0
    h = _top_down(np.asarray(hidden.cpu() if isinstance(hidden, torch.Tensor) else hidden))
    img[h] *= 0.3
    return img.astype(np.uint8)


def reveal_figure(panels: list, pushes: list, grid, height: int = 240) -> np.ndarray:
    """`hidden_image` of the reset scene and after each push, side by side, each push drawn
    in red on the panel after it. panels: (semantics, hidden) pairs; pushes: objects with
    `start` and `end` (m), one fewer than panels."""
    images = []
    for k, (sem, hid) in enumerate(panels):
        c = _Canvas(hidden_image(sem, hid), grid, height)
        if k:
            c.arrow(pushes[k - 1], (220, 30, 30), 3)
        images.append(c.array())
    return side_by_side(images, height)


def informed_figure(belief: Belief, grid, stages, height: int = 320) -> np.ndarray:
    """The informed sampler's four stages side by side (paper Fig. 3): (a) belief, (b) the
    uncertainty-based distance map with the targets, (c) visibility corridors with the
    occluders shaded, (d) pushing sectors with the candidates (feasible ones green)."""
    a = _Canvas(belief_image(belief), grid, height)
    b = _Canvas(scalar_image(stages.distance), grid, height)
    b.targets(stages)
    shaded = belief_image(belief).astype(np.float32)
    mask = _top_down(np.isin(stages.instances, stages.occluders))
    shaded[mask] = shaded[mask] * 0.4 + np.array([255, 215, 0]) * 0.6
    c = _Canvas(shaded.astype(np.uint8), grid, height)
    c.corridors(stages)
    c.targets(stages)
    d = _Canvas(belief_image(belief), grid, height)
    d.sectors(stages)
    for p in stages.candidates:
        d.arrow(p, (120, 120, 120), 1)
    for p in stages.feasible:
        d.arrow(p, (20, 170, 40), 2)
    gap = np.full((height, 8, 3), 255, np.uint8)
    panels = [a.array(), gap, b.array(), gap, c.array(), gap, d.array()]
    return np.concatenate(panels, axis=1)
