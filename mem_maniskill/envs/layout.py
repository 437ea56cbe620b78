"""Cluttered-shelf layouts: which objects stand where, drawn from a seeded RNG.

Pure numpy, no simulator: a layout is a list of placements on the board whose footprints do
not overlap (with a clearance) and stay inside the walls. Large items are biased to the
front half and small ones to the back so that the front row hides the back (DESIGN.md 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mem_maniskill.envs.catalogue import CATALOGUE, ObjectClass
from mem_maniskill.envs.config import SceneDistribution, ShelfGeometry


@dataclass(frozen=True)
class Placement:
    """One object on the board: class, centre (x, y) of its base, yaw about z (rad)."""

    label: int
    x: float
    y: float
    yaw: float

    @property
    def cls(self) -> ObjectClass:
        return CATALOGUE[self.label - 1]


def _corners(p: Placement, grow: float) -> np.ndarray:
    sx, sy = p.cls.footprint
    hx, hy = sx / 2 + grow, sy / 2 + grow
    c, s = np.cos(p.yaw), np.sin(p.yaw)
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return local @ np.array([[c, s], [-s, c]]) + np.array([p.x, p.y])


def _is_round(p: Placement) -> bool:
    return p.cls.parts[0].kind == "cylinder"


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
    sx, sy = rect.cls.footprint
    c, s = np.cos(rect.yaw), np.sin(rect.yaw)
    d = center - np.array([rect.x, rect.y])
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    half = np.array([sx / 2 + grow, sy / 2 + grow])
    nearest = np.clip(local, -half, half)
    return float(np.linalg.norm(local - nearest)) < radius


def footprints_overlap(a: Placement, b: Placement, gap: float) -> bool:
    """True when the two footprints come closer than `gap`."""
    if _is_round(a) and _is_round(b):
        dist = np.hypot(a.x - b.x, a.y - b.y)
        return dist < a.cls.footprint[0] / 2 + b.cls.footprint[0] / 2 + gap
    if _is_round(a) or _is_round(b):
        circ, rect = (a, b) if _is_round(a) else (b, a)
        return _circle_rect_overlap(
            np.array([circ.x, circ.y]), circ.cls.footprint[0] / 2 + gap, rect, 0.0
        )
    return _rect_rect_overlap(_corners(a, gap / 2), _corners(b, gap / 2))


def footprint_extent(p: Placement) -> tuple[float, float]:
    """Half extents of the footprint's axis-aligned bounding box."""
    if _is_round(p):
        r = p.cls.footprint[0] / 2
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
        cls = CATALOGUE[rng.randint(len(CATALOGUE))]
        if covered + cls.footprint_area > board_area * dist.coverage[1] and len(placed) >= (
            dist.min_objects
        ):
            continue
        yaw = rng.uniform(-np.pi, np.pi)
        # Depth fraction from the front: large items near 0, small ones near 1.
        u = rng.beta(1.0, dist.front_bias) if cls.is_large else rng.beta(dist.front_bias, 1.0)
        cand = Placement(cls.label, 0.0, 0.0, yaw)
        ex, ey = footprint_extent(cand)
        lo_x, hi_x = x0 + ex + dist.min_gap, x1 - ex - dist.min_gap
        lo_y, hi_y = y0 + ey + dist.min_gap, y1 - ey - dist.min_gap
        if lo_x >= hi_x or lo_y >= hi_y:
            continue
        cand = Placement(cls.label, rng.uniform(lo_x, hi_x), lo_y + u * (hi_y - lo_y), yaw)
        if any(footprints_overlap(cand, q, dist.min_gap) for q in placed):
            continue
        placed.append(cand)
        covered += cls.footprint_area
    return placed


def coverage(layout: list[Placement], shelf: ShelfGeometry) -> float:
    """Fraction of the board area covered by the layout's footprints."""
    return sum(p.cls.footprint_area for p in layout) / (shelf.width * shelf.depth)
