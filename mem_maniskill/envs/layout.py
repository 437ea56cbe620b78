"""Cluttered-shelf layouts: which objects stand where, drawn from a seeded RNG.

Pure numpy, no simulator: a layout is a list of placements on the board whose footprints do
not overlap (with a clearance) and stay inside the walls. Each instance is its class scaled
per axis by factors drawn in the configured ranges. Large items go to the front (biased, or
only in the front half) and small ones to the back, so that the front row hides the back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mem_maniskill.envs.catalogue import CATALOGUE, ObjectClass
from mem_maniskill.envs.config import SceneDistribution
from mem_maniskill.geometry.shelf import ShelfGeometry


@dataclass(frozen=True)
class Placement:
    """One object on the board: class, centre (x, y) of its base, yaw about z (rad), and the
    instance's scale factors (x, y, height) of the class's parts."""

    label: int
    x: float
    y: float
    yaw: float
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        s = tuple(self.scale)
        if len(s) != 3 or not all(math.isfinite(v) and v > 0 for v in s):
            raise ValueError(f"Placement.scale={self.scale}: need 3 finite factors > 0")

    @property
    def cls(self) -> ObjectClass:
        """The catalogue class (unscaled)."""
        return CATALOGUE[self.label - 1]

    @cached_property
    def shape(self) -> ObjectClass:
        """The instance: the class with its parts scaled by `scale`."""
        return self.cls.scaled(self.scale)


def _corners(p: Placement, grow: float) -> np.ndarray:
    sx, sy = p.shape.footprint
    hx, hy = sx / 2 + grow, sy / 2 + grow
    c, s = np.cos(p.yaw), np.sin(p.yaw)
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return local @ np.array([[c, s], [-s, c]]) + np.array([p.x, p.y])


def _is_round(p: Placement) -> bool:
    return p.shape.parts[0].kind == "cylinder"


def _rect_rect_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() <= pb.min() or pb.max() <= pa.min():
                return False
    return True


def _circle_rect_overlap(center: np.ndarray, radius: float, rect: Placement, grow: float) -> bool:
    sx, sy = rect.shape.footprint
    c, s = np.cos(rect.yaw), np.sin(rect.yaw)
    d = center - np.array([rect.x, rect.y])
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    half = np.array([sx / 2 + grow, sy / 2 + grow])
    nearest = np.clip(local, -half, half)
    return float(np.linalg.norm(local - nearest)) < radius


def footprints_overlap(a: Placement, b: Placement, gap: float) -> bool:
    """True when the two footprints come closer than `gap`."""
    reach = (math.hypot(*a.shape.footprint) + math.hypot(*b.shape.footprint)) / 2 + gap
    if math.hypot(a.x - b.x, a.y - b.y) >= reach:  # bounding circles apart: a quick no
        return False
    if _is_round(a) and _is_round(b):
        dist = np.hypot(a.x - b.x, a.y - b.y)
        return dist < a.shape.footprint[0] / 2 + b.shape.footprint[0] / 2 + gap
    if _is_round(a) or _is_round(b):
        circ, rect = (a, b) if _is_round(a) else (b, a)
        return _circle_rect_overlap(
            np.array([circ.x, circ.y]), circ.shape.footprint[0] / 2 + gap, rect, 0.0
        )
    return _rect_rect_overlap(_corners(a, gap / 2), _corners(b, gap / 2))


def footprint_extent(p: Placement) -> tuple[float, float]:
    """Half extents of the footprint's axis-aligned bounding box."""
    if _is_round(p):
        r = p.shape.footprint[0] / 2
        return r, r
    pts = _corners(p, 0.0)
    return float(np.ptp(pts[:, 0]) / 2), float(np.ptp(pts[:, 1]) / 2)


def sample_layout(
    rng: np.random.RandomState, shelf: ShelfGeometry, dist: SceneDistribution
) -> list[Placement]:
    """Draw a cluttered layout; deterministic for a given RNG state.

    Objects are added until the covered fraction of the board reaches a target drawn from
    `dist.coverage` (and at least `dist.min_objects` stand), or `dist.max_objects` is hit.
    """
    dist.validate()
    board_area = shelf.width * shelf.depth
    target = rng.uniform(*dist.coverage)
    x0, y0, _ = shelf.interior_min
    x1, y1, _ = shelf.interior_max
    placed: list[Placement] = []
    covered = 0.0
    for _ in range(dist.max_attempts):
        enough = covered / board_area >= target and len(placed) >= dist.min_objects
        if enough or len(placed) >= dist.max_objects:
            break
        label = int(rng.randint(len(CATALOGUE))) + 1
        scale = (*rng.uniform(*dist.scale_xy, size=2), rng.uniform(*dist.scale_z))
        cand = Placement(label, 0.0, 0.0, rng.uniform(-np.pi, np.pi), tuple(map(float, scale)))
        area = cand.shape.footprint_area
        if covered + area > board_area * dist.coverage[1] and len(placed) >= dist.min_objects:
            continue
        u = _depth_fraction(rng, cand.cls, dist)
        ex, ey = footprint_extent(cand)
        lo_x, hi_x = x0 + ex + dist.min_gap, x1 - ex - dist.min_gap
        lo_y, hi_y = y0 + ey + dist.min_gap, y1 - ey - dist.min_gap
        if lo_x >= hi_x or lo_y >= hi_y:
            continue
        cand = Placement(
            label, rng.uniform(lo_x, hi_x), lo_y + u * (hi_y - lo_y), cand.yaw, cand.scale
        )
        if any(footprints_overlap(cand, q, dist.min_gap) for q in placed):
            continue
        placed.append(cand)
        covered += area
    return placed


def _depth_fraction(rng: np.random.RandomState, cls: ObjectClass, dist: SceneDistribution) -> float:
    """Where an object stands between the front (0) and the back (1) of the board: large
    classes near the front (only in the front half with `dist.large_front_half`), small ones
    near the back, each Beta-distributed with `dist.front_bias`."""
    if not cls.is_large:
        return float(rng.beta(dist.front_bias, 1.0))
    u = float(rng.beta(1.0, dist.front_bias))
    return u / 2 if dist.large_front_half else u


def coverage(layout: list[Placement], shelf: ShelfGeometry) -> float:
    """Fraction of the board area covered by the layout's footprints."""
    return sum(p.shape.footprint_area for p in layout) / (shelf.width * shelf.depth)
