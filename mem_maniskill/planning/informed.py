"""Uncertainty-informed push sampling (paper Sec. III-C), in four stages on the top-down map.

1. `target_locations`: distance transform of the thresholded uncertainty (u_s, or u_o for the
   u_o|u_o variant; cells below 0.1 are certain), scaled by occupancy uncertainty; at most 5
   maxima with a minimum pairwise distance.
2. `visibility_corridors`: rays from each target to every column of the shelf front; rays with
   the same sequence of object instances are clustered (up to a width of 2 n_c + 1 rays) and
   scored k1 w + k2 l + k3 p_occ + k4 n_occ (k = 2, 3, 4, 5); the occluder nearest the front in
   the best corridor is the push target. Instances are connected regions of one label.
3. `pushing_sectors`: radial rays from the occluder's centroid out to n_c, grouped into 30 deg
   sectors within the fan of 60-300 deg around it (0 = toward the robot: sideways and
   backward-oblique pushes included), scored by free length minus occupancy and occupancy
   uncertainty (walls and other objects end a ray).
4. `push_candidates`: n_p start points on the contour opposite the sector, directions
   interpolated across it, lengths that carry the object across without reaching what is beyond.

Every stage returns its intermediate maps (`InformedStages`) for plotting. Grid cells are
(x, y) indices of the top-down map: y index 0 is the shelf front.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy import ndimage

from mem_maniskill.geometry.push import FAN_DEG, PushConfig
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.topdown import object_instances, top_down_maps
from mem_maniskill.planning.pushes import Push, all_feasible


@dataclass
class InformedPushConfig:
    """Uncertainty-informed push sampling (constants of the paper's hyperparameter table)."""

    variant: Literal["us|uo", "uo|uo"] = "us|uo"
    """Uncertainty of the distance map | of the pushing corridor: u_s|u_o (paper) or u_o|u_o."""
    certain_threshold: float = 0.1
    """Cells whose (normalised) uncertainty is below this count as certain."""
    max_targets: int = 5
    min_target_distance: float = 0.08
    """Minimum pairwise distance between target locations (m)."""
    occupied_threshold: float = 0.5
    """A cell is occupied when the column's highest expected occupancy exceeds this."""
    min_instance_cells: int = 4
    """Smaller connected regions are not object instances (noise)."""
    corridor_radius: float = 0.15
    """n_c (m): half width of a visibility corridor, reach of the pushing-corridor rays."""
    k: tuple[float, float, float, float] = (2.0, 3.0, 4.0, 5.0)
    """Corridor score weights k1..k4 (width, length, occupancy x unknown, occluders)."""
    ray_step_deg: float = 5.0
    sector_deg: float = 30.0
    fan_deg: tuple[float, float] = FAN_DEG
    """Push directions allowed around the occluder (deg, 0 = toward the robot)."""
    sectors_tried: int = 3
    """Best non-overlapping pushing sectors tried per occluder, in score order."""
    n_p: int = 3
    """Push candidates per occluder."""
    clearance: float = 0.02
    """Gap between the tool's footprint (`PushConfig.tool_width` across, `tool_ahead` ahead of
    the tool point) and the object's contour at the start (m)."""
    margin: float = 0.03
    """The object is stopped this short of the next obstacle, and carried this far past its
    own width (m); the length stays within `PushConfig.min_length`..`max_length`."""

    def validate(self) -> None:
        if self.variant not in ("us|uo", "uo|uo"):
            raise ValueError(f"variant={self.variant!r}: allowed 'us|uo', 'uo|uo'")
        if self.max_targets < 1 or self.n_p < 1:
            raise ValueError(f"max_targets={self.max_targets}, n_p={self.n_p}: must be >= 1")
        if not 0 < self.sector_deg <= 90:
            raise ValueError(f"sector_deg={self.sector_deg}: allowed (0, 90]")


@dataclass
class Corridor:
    """A visibility corridor: rays from `target` to front columns [x0, x1] through `objects`."""

    target: tuple[int, int]
    columns: tuple[int, int]
    objects: tuple[int, ...]
    """Instance ids met from the target toward the front (the last is nearest the front)."""
    width: float
    length: float
    p_occ: float
    score: float


@dataclass
class Sector:
    """A pushing sector around an occluder: directions [a0, a1] (rad, world x-y plane)."""

    instance: int
    angles: tuple[float, float]
    score: float
    reach: float
    """Mean free length of the sector's rays (m)."""


@dataclass
class InformedStages:
    """What each stage produced (maps are [X, Y] top-down arrays)."""

    uncertainty: np.ndarray
    distance: np.ndarray
    targets: list[tuple[int, int]] = field(default_factory=list)
    instances: np.ndarray | None = None
    corridors: list[Corridor] = field(default_factory=list)
    best_corridors: list[Corridor] = field(default_factory=list)
    occluders: list[int] = field(default_factory=list)
    sectors: list[Sector] = field(default_factory=list)
    candidates: list[Push] = field(default_factory=list)
    feasible: list[Push] = field(default_factory=list)


# ------------------------------------------------------------------ stage 1
def target_locations(
    maps: dict[str, np.ndarray], grid: GridSpec, cfg: InformedPushConfig
) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """(uncertainty map, distance map, targets): the distance of each uncertain cell to the
    nearest certain one, scaled by u_o; up to `max_targets` maxima `min_target_distance` apart."""
    u = maps["u_s"] if cfg.variant == "us|uo" else maps["u_o"]
    uncertain = u >= cfg.certain_threshold
    dist = ndimage.distance_transform_edt(uncertain) * maps["u_o"] if uncertain.any() else u * 0
    score = dist.copy()
    min_cells = cfg.min_target_distance / grid.voxel_size
    xs, ys = np.meshgrid(np.arange(u.shape[0]), np.arange(u.shape[1]), indexing="ij")
    targets: list[tuple[int, int]] = []
    while len(targets) < cfg.max_targets:
        i, j = np.unravel_index(int(np.argmax(score)), score.shape)
        if score[i, j] <= 0:
            break
        targets.append((int(i), int(j)))
        score[np.hypot(xs - i, ys - j) < min_cells] = 0
    return u, dist, targets


# ------------------------------------------------------------------ stage 2
def _ray_cells(a: np.ndarray, b: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Cells [N, 2] along the segment a -> b (cell coordinates), half-cell steps, in bounds."""
    n = max(2, int(math.ceil(np.hypot(*(b - a)) * 2)) + 1)
    pts = a + np.linspace(0, 1, n)[:, None] * (b - a)
    cells = np.floor(pts + 0.5).astype(int)
    keep = (
        (cells[:, 0] >= 0)
        & (cells[:, 0] < shape[0])
        & (cells[:, 1] >= 0)
        & (cells[:, 1] < shape[1])
    )
    return cells[keep]


def visibility_corridors(
    target: tuple[int, int],
    maps: dict[str, np.ndarray],
    instances: np.ndarray,
    grid: GridSpec,
    cfg: InformedPushConfig,
) -> list[Corridor]:
    """Corridors from `target` to the shelf front, scored (highest first)."""
    nx, ny = instances.shape
    own = instances[target]
    t = np.array(target, dtype=np.float64)
    weighted = maps["occupancy"] * maps["u_o"]
    rays = []
    for x in range(nx):
        cells = _ray_cells(t, np.array([x, 0.0]), (nx, ny))
        ids = instances[cells[:, 0], cells[:, 1]]
        seq: list[int] = []
        for i in ids:
            if i and i != own and (not seq or seq[-1] != i):
                seq.append(int(i))
        p = float(weighted[cells[:, 0], cells[:, 1]].mean())
        rays.append((tuple(seq), p, float(np.hypot(x - t[0], t[1]))))
    max_rays = 2 * round(cfg.corridor_radius / grid.voxel_size) + 1
    k1, k2, k3, k4 = cfg.k
    corridors: list[Corridor] = []
    x0 = 0
    for x in range(1, nx + 1):
        if x == nx or rays[x][0] != rays[x0][0] or x - x0 == max_rays:
            group = rays[x0:x]
            seq = group[0][0]
            w = len(group) / max_rays
            ln = float(np.mean([g[2] for g in group])) / ny
            p = float(np.mean([g[1] for g in group]))
            corridors.append(
                Corridor(
                    target, (x0, x - 1), seq, w, ln, p, k1 * w + k2 * ln + k3 * p + k4 * len(seq)
                )
            )
            x0 = x
    return sorted(corridors, key=lambda c: -c.score)


# ------------------------------------------------------------------ stage 3
def _centroid(instances: np.ndarray, inst: int) -> np.ndarray:
    return np.argwhere(instances == inst).mean(axis=0)


def pushing_sectors(
    inst: int,
    maps: dict[str, np.ndarray],
    instances: np.ndarray,
    grid: GridSpec,
    cfg: InformedPushConfig,
) -> list[Sector]:
    """Non-overlapping 30 deg sectors of push directions for instance `inst`, best first.

    A ray starts at the object's contour and runs n_c beyond it; it ends early at another object or
    at the shelf's walls and front. Sector score = mean free length (fraction of n_c) - mean
    occupancy - mean occupancy uncertainty along the rays.
    """
    angles = np.radians(np.arange(0.0, 360.0, cfg.ray_step_deg))
    radius = cfg.corridor_radius / grid.voxel_size
    c = _centroid(instances, inst)
    size = float(np.hypot(*(np.argwhere(instances == inst) - c).T).max()) + 1.0
    r = np.arange(0.0, size + radius + 1e-9, 0.5)  # steps along a ray, cells
    rays = [_ray_profile(inst, c, r, a, maps, instances, cfg) for a in angles]
    free, occ, unc = (np.array(col) for col in zip(*rays, strict=True))
    return _best_sectors(inst, angles, free / radius, occ, unc, cfg)


def _ray_profile(
    inst: int,
    c: np.ndarray,
    r: np.ndarray,
    angle: float,
    maps: dict[str, np.ndarray],
    instances: np.ndarray,
    cfg: InformedPushConfig,
) -> tuple[float, float, float]:
    """Along the ray from centroid `c` at `angle`, sampled at distances `r` (cells), from
    the object's contour on: the free length before a blocker, the mean occupancy and the
    mean occupancy uncertainty; (0, 1, 1) when the ray never leaves the object."""
    nx, ny = instances.shape
    pts = c + r[:, None] * np.array([math.cos(angle), math.sin(angle)])
    cells = np.floor(pts + 0.5).astype(int)
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
    cl = np.clip(cells, 0, [nx - 1, ny - 1])
    mine = inside & (instances[cl[:, 0], cl[:, 1]] == inst)
    start = int(np.nonzero(mine)[0].max()) + 1 if mine.any() else 0  # past the contour
    if start >= len(r):
        return 0.0, 1.0, 1.0
    p = np.where(inside, maps["occupancy"][cl[:, 0], cl[:, 1]], 1.0)[start:]
    uo = np.where(inside, maps["u_o"][cl[:, 0], cl[:, 1]], 1.0)[start:]
    other = (instances[cl[:, 0], cl[:, 1]] > 0)[start:]
    blocked = ~inside[start:] | other | (p > cfg.occupied_threshold)
    stop = int(np.argmax(blocked)) if blocked.any() else len(p)
    free = float(r[start + stop - 1] - r[start]) if stop > 0 else 0.0
    return free, float(p.mean()), float(uo.mean())


def _best_sectors(
    inst: int,
    angles: np.ndarray,
    free: np.ndarray,
    occ: np.ndarray,
    unc: np.ndarray,
    cfg: InformedPushConfig,
) -> list[Sector]:
    """Score every sector of rays inside the fan and keep the best non-overlapping ones."""
    width = max(1, int(round(cfg.sector_deg / cfg.ray_step_deg)))
    n = len(angles)
    fan = (np.degrees(angles) + 90.0) % 360.0
    in_fan = (fan >= cfg.fan_deg[0] - 1e-6) & (fan <= cfg.fan_deg[1] + 1e-6)
    scored = []
    for s in range(n):
        idx = (s + np.arange(width + 1)) % n
        if not in_fan[idx].all():
            continue
        score = free[idx].mean() - occ[idx].mean() - unc[idx].mean()
        scored.append((float(score), s, float(free[idx].mean() * cfg.corridor_radius)))
    scored.sort(key=lambda t: -t[0])
    out: list[Sector] = []
    taken = np.zeros(n, dtype=bool)
    for score, s, reach in scored:
        idx = (s + np.arange(width + 1)) % n
        if taken[idx].any():
            continue
        taken[idx] = True
        a0 = float(angles[s])
        out.append(Sector(inst, (a0, a0 + math.radians(cfg.sector_deg)), score, reach))
        if len(out) == cfg.sectors_tried:
            break
    return out


# ------------------------------------------------------------------ stage 4
def push_candidates(
    sector: Sector,
    instances: np.ndarray,
    grid: GridSpec,
    cfg: InformedPushConfig,
    push: PushConfig | None = None,
) -> list[Push]:
    """n_p pushes across the sector: start behind the contour opposite each direction (the
    robot's tool and length limits: `push`, default `PushConfig()`)."""
    push = push or PushConfig()
    cells = np.argwhere(instances == sector.instance).astype(np.float64)
    c = cells.mean(axis=0)
    o = np.array(grid.origin[:2])
    vs = grid.voxel_size
    hx, hy = push.tool_width / 2, push.tool_ahead  # the tool's footprint ahead of its point
    out = []
    fractions = [0.5] if cfg.n_p == 1 else np.linspace(0, 1, cfg.n_p)
    for f in fractions:
        a = sector.angles[0] + f * (sector.angles[1] - sector.angles[0])
        d = np.array([math.cos(a), math.sin(a)])
        proj = (cells - c) @ d
        back = (-proj.min() + 0.5) * vs  # centroid to contour, opposite d (m)
        width = (proj.max() - proj.min() + 1) * vs
        gap = hx * abs(d[0]) + hy * abs(d[1]) + cfg.clearance
        start = o + (c + 0.5) * vs - d * (back + gap)
        carry = min(width + cfg.margin, max(0.0, sector.reach - cfg.margin))
        length = float(np.clip(gap + carry, push.min_length, push.max_length))
        out.append(Push((float(start[0]), float(start[1])), (float(d[0]), float(d[1])), length))
    return out


class InformedPushSampler:
    """The four stages; `sample` keeps the feasible candidates and stores `stages`."""

    def __init__(
        self,
        grid: GridSpec,
        config: InformedPushConfig | None = None,
        push: PushConfig | None = None,
    ):
        self.grid = grid
        self.cfg = config or InformedPushConfig()
        self.push = push or PushConfig()
        self.cfg.validate()
        self.stages: InformedStages | None = None

    def sample(
        self,
        belief: Belief,
        count: int,
        feasible: Callable[[list[Push]], list[bool]] = all_feasible,
        index: int = 0,
    ) -> list[Push]:
        """Up to `count` feasible pushes, occluders of the best-scored targets first (each
        sector's candidates checked as one batch)."""
        if count < 1:
            raise ValueError(f"count={count}: must be >= 1")
        cfg, g = self.cfg, self.grid
        maps = top_down_maps(belief, index)
        u, dist, targets = target_locations(maps, g, cfg)
        inst = object_instances(maps, cfg.occupied_threshold, cfg.min_instance_cells)
        st = InformedStages(u, dist, targets, inst)
        self.stages = st
        for t in targets:
            corridors = visibility_corridors(t, maps, inst, g, cfg)
            st.corridors += corridors
            blocked = [c for c in corridors if c.objects]
            if not blocked:
                continue  # the target is visible: the view planner's job
            best = blocked[0]
            st.best_corridors.append(best)
            occluder = best.objects[-1]
            if occluder in st.occluders:
                continue
            st.occluders.append(occluder)
            for sector in pushing_sectors(occluder, maps, inst, g, cfg):
                pushes = push_candidates(sector, inst, g, cfg, self.push)
                st.sectors.append(sector)
                st.candidates += pushes
                valid = [p for p in pushes if _valid(p, g)]
                ok = [p for p, f in zip(valid, feasible(valid) if valid else []) if f]
                st.feasible += ok
                if ok:
                    break
            if len(st.feasible) >= count:
                break
        return st.feasible[:count]


def _valid(p: Push, grid: GridSpec) -> bool:
    """Start on the board's x range and not behind the shelf (the arm enters from the front)."""
    lo, hi = grid.origin, np.array(grid.origin) + np.array(grid.extent)
    return lo[0] <= p.start[0] <= hi[0] and p.start[1] <= hi[1]
