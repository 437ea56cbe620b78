"""Swept volume of a push: the gripper body's footprint swept along the stroke, on the grid.

The footprint is a convex polygon (the gripper seen from above at its yaw and roll) and the
stroke a straight translation, so what the body sweeps is the convex hull of the footprint at
the start and at the end of the stroke, between two heights.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from mem_maniskill.mapping.grid import GridSpec


@dataclass(frozen=True)
class SweptVolume:
    """What the gripper body sweeps during a push stroke (world frame, m, rad)."""

    start: tuple[float, float]
    """Tool point (x, y) at the start of the stroke."""
    end: tuple[float, float]
    """Tool point (x, y) at the end of the stroke."""
    heading: float
    """Yaw of the gripper's approach axis (rad, 0 = +x, pi/2 = +y into the shelf)."""
    roll: int
    """0: fingers side by side horizontally; 90: stacked vertically."""
    footprint: tuple[tuple[float, float], ...]
    """Corners (x, y) of the body's footprint at the start, counter-clockwise."""
    z: tuple[float, float]
    """Height range of the body (m, world z)."""

    @property
    def direction(self) -> np.ndarray:
        d = np.asarray(self.end, dtype=np.float64) - np.asarray(self.start, dtype=np.float64)
        return d / max(float(np.linalg.norm(d)), 1e-12)

    @property
    def length(self) -> float:
        return float(np.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1]))

    @property
    def polygon(self) -> np.ndarray:
        """[N, 2] corners of the swept region (convex hull of footprint at start and end)."""
        f = np.asarray(self.footprint, dtype=np.float64)
        shift = np.asarray(self.end, dtype=np.float64) - np.asarray(self.start, dtype=np.float64)
        return convex_hull(np.concatenate([f, f + shift]))

    def profile(self) -> tuple[float, float, float]:
        """(lead, lateral min, lateral max): how far the footprint reaches ahead of the tool
        point along the stroke and to either side of it (left of the stroke positive)."""
        f = np.asarray(self.footprint, dtype=np.float64) - np.asarray(self.start)
        d = self.direction
        lateral = f @ np.array([-d[1], d[0]])
        return float((f @ d).max()), float(lateral.min()), float(lateral.max())

    @property
    def width(self) -> float:
        """Extent of the swept band across the stroke (m)."""
        _, lo, hi = self.profile()
        return hi - lo

    def to_dict(self) -> dict:
        return {
            "start": list(self.start),
            "end": list(self.end),
            "heading": self.heading,
            "roll": self.roll,
            "footprint": [list(p) for p in self.footprint],
            "z": list(self.z),
        }

    @classmethod
    def from_dict(cls, d: dict) -> SweptVolume:
        return cls(
            tuple(float(v) for v in d["start"]),
            tuple(float(v) for v in d["end"]),
            float(d["heading"]),
            int(d["roll"]),
            tuple((float(a), float(b)) for a, b in d["footprint"]),
            tuple(float(v) for v in d["z"]),
        )

    @classmethod
    def band(
        cls,
        start: tuple[float, float],
        end: tuple[float, float],
        width: float,
        z: tuple[float, float],
    ) -> SweptVolume:
        """The stroke of a tool `width` wide with no extent along it (records made before the
        footprint was stored: the tool pointed along the stroke)."""
        a, b = np.asarray(start, np.float64), np.asarray(end, np.float64)
        d = (b - a) / max(float(np.linalg.norm(b - a)), 1e-12)
        n = np.array([-d[1], d[0]]) * width / 2
        corners = [a - n, a + n]
        heading = math.atan2(d[1], d[0])
        return cls(
            (float(a[0]), float(a[1])),
            (float(b[0]), float(b[1])),
            heading,
            0,
            tuple((float(p[0]), float(p[1])) for p in corners),
            (float(z[0]), float(z[1])),
        )


def convex_hull(points: np.ndarray) -> np.ndarray:
    """[N, 2] -> hull corners [M, 2], counter-clockwise (Andrew's monotone chain)."""
    pts = sorted(set(map(tuple, np.round(points, 9).tolist())))
    if len(pts) <= 2:
        return np.asarray(pts, dtype=np.float64)

    def half(seq: list) -> list:
        out: list = []
        for p in seq:
            while len(out) >= 2:
                (ax, ay), (bx, by) = out[-2], out[-1]
                if (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) > 0:
                    break
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.asarray(lower[:-1] + upper[:-1], dtype=np.float64)


def inside_polygon(points: torch.Tensor, polygon: np.ndarray, pad: float = 0.0) -> torch.Tensor:
    """[...] bool: points [..., 2] inside (or on) the convex counter-clockwise `polygon`
    grown by `pad` (m)."""
    poly = torch.as_tensor(polygon, dtype=torch.float32)
    a, b = poly, torch.roll(poly, -1, dims=0)
    edge = b - a
    norm = edge.norm(dim=-1).clamp(min=1e-12)
    # Signed distance to the left of each edge (inside for a counter-clockwise polygon).
    rel = points[..., None, :] - a
    left = (edge[:, 0] * rel[..., 1] - edge[:, 1] * rel[..., 0]) / norm
    return (left >= -pad - 1e-6).all(dim=-1)


def swept_cells(swept: SweptVolume, grid: GridSpec) -> torch.Tensor:
    """[X, Y] bool: top-down cells whose centre lies in the swept region."""
    return inside_polygon(grid.centers()[:, :, 0, :2], swept.polygon)


def swept_mask(swept: SweptVolume, grid: GridSpec) -> torch.Tensor:
    """[X, Y, Z] bool: voxels of the swept region inside its height range."""
    c = grid.centers()
    z = (c[..., 2] >= swept.z[0]) & (c[..., 2] <= swept.z[1])
    return swept_cells(swept, grid)[..., None] & z
