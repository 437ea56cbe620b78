"""Push candidates: the `Push` action and the random push sampler of the POMDP-CNABU-Push
baseline (Marques et al.).

The random sampler draws start points on the frontier of confidently occupied cells (free
cells next to them at the pusher's height), points each push at the nearest occupied cell
with a little jitter, keeps directions within the paper's fan (`FAN_DEG`: none toward the
robot), draws the length uniformly, and keeps the first candidates that the feasibility check
(IK + collision against the shelf, e.g. `MEMShelfEnv.plan_push`) accepts. The mapping loop's
check also asks the map for a clear way in and out (`planning.approach`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
import torch.nn.functional as F

from mem_maniskill.geometry.push import (
    FAN_DEG,
    PushConfig,
    entry_headings,
    fan_angle,
    swept_volume,
)
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.swept import SweptVolume


@dataclass(frozen=True)
class Push:
    """A push at the fixed tool height: start (x, y) on the board, unit direction, length (m)."""

    start: tuple[float, float]
    direction: tuple[float, float]
    length: float

    @property
    def end(self) -> tuple[float, float]:
        return (
            self.start[0] + self.length * self.direction[0],
            self.start[1] + self.length * self.direction[1],
        )

    def predicted_yaw(self, cfg: PushConfig) -> float:
        """The gripper yaw a candidate is judged at (its swept volume, its ways in and out):
        the first entry heading (`geometry.push.entry_headings`), with roll 0."""
        return entry_headings(torch.tensor(self.direction), cfg)[0]

    def predicted_swept(self, cfg: PushConfig, shelf: ShelfGeometry) -> SweptVolume:
        """What the gripper body sweeps in the stroke at `predicted_yaw`, roll 0: what the
        candidate's predictions and checks are made with."""
        return swept_volume(self.start, self.end, self.predicted_yaw(cfg), 0, cfg, shelf)


@dataclass
class RandomPushConfig:
    """Random push sampling."""

    occupied_threshold: float = 0.7
    """Cells whose occupancy in the tool's height band exceeds this are confidently occupied."""
    band: tuple[float, float] = (0.0275, 0.125)
    """Height band above the board the pusher sweeps (m): the gripper body around the tool
    point at the default tool height (`PushConfig.tool_height` + `body_z(0)`)."""
    clearance: float = 0.02
    """Start points keep half the tool width (`PushConfig.tool_width`) plus up to this much (m)
    from occupied cells."""
    jitter_deg: float = 15.0
    max_tries: int = 60
    fan_deg: tuple[float, float] = FAN_DEG
    """Allowed push directions (deg, 0 = toward the robot, 180 = into the shelf)."""

    def validate(self) -> None:
        if not 0.0 < self.occupied_threshold < 1.0:
            raise ValueError(
                f"random_push.occupied_threshold={self.occupied_threshold}: allowed (0, 1)"
            )
        if not 0.0 <= self.band[0] < self.band[1]:
            raise ValueError(f"random_push.band={self.band}: need 0 <= low < high")
        if self.clearance < 0 or self.jitter_deg < 0:
            raise ValueError(
                f"random_push.clearance={self.clearance}, jitter_deg={self.jitter_deg}: "
                "must be >= 0"
            )
        if self.max_tries < 1:
            raise ValueError(f"random_push.max_tries={self.max_tries}: must be >= 1")
        if not 0.0 <= self.fan_deg[0] < self.fan_deg[1] <= 360.0:
            raise ValueError(f"random_push.fan_deg={self.fan_deg}: need 0 <= a < b <= 360")


def occupied_cells(
    belief: Belief, grid: GridSpec, cfg: RandomPushConfig, index: int = 0
) -> torch.Tensor:
    """[X, Y] bool: confidently occupied somewhere in the pusher's height band."""
    z = grid.origin[2] + (torch.arange(grid.shape[2]) + 0.5) * grid.voxel_size
    band = (z >= grid.origin[2] + cfg.band[0]) & (z <= grid.origin[2] + cfg.band[1])
    p = belief.occupancy_prob()[index].cpu()
    return (p[..., band] > cfg.occupied_threshold).any(dim=-1)


def _grow(mask: torch.Tensor, r: int) -> torch.Tensor:
    return F.max_pool2d(mask.float()[None, None], 2 * r + 1, 1, r)[0, 0] > 0 if r > 0 else mask


def frontier_cells(occupied: torch.Tensor, inner: int, outer: int) -> torch.Tensor:
    """[X, Y] bool: cells more than `inner` and at most `outer` cells (Chebyshev) from the
    nearest occupied cell: where the tool can stand just clear of an object."""
    return _grow(occupied, outer) & ~_grow(occupied, inner)


def in_fan(direction: tuple[float, float], fan_deg: tuple[float, float]) -> bool:
    """Whether a direction lies in the fan [a, b] (deg, `fan_angle` convention)."""
    a = fan_angle(direction)
    return fan_deg[0] - 1e-6 <= a <= fan_deg[1] + 1e-6


class PushSampler(Protocol):
    """What the mapping loop needs of a push sampler (random or uncertainty-informed)."""

    def sample(
        self,
        belief: Belief,
        count: int,
        feasible: Callable[[list[Push]], list[bool]] = ...,
        index: int = 0,
    ) -> list[Push]:
        """Up to `count` pushes that `feasible` (verdicts of a batch of candidates, e.g.
        `MEMShelfEnv.pushes_feasible`) accepts, for env `index` of the belief."""
        ...


def all_feasible(pushes: list[Push]) -> list[bool]:
    """The feasibility check that accepts every candidate."""
    return [True] * len(pushes)


class RandomPushSampler:
    """Random pushes from the frontier of confidently occupied cells toward them; lengths and
    the tool's width are the robot's (`push`, default `PushConfig()`)."""

    def __init__(
        self,
        grid: GridSpec,
        config: RandomPushConfig | None = None,
        seed: int = 0,
        push: PushConfig | None = None,
    ):
        self.grid = grid
        self.cfg = config or RandomPushConfig()
        self.push = push or PushConfig()
        self.rng = np.random.RandomState(seed)

    def sample(
        self,
        belief: Belief,
        count: int,
        feasible: Callable[[list[Push]], list[bool]] = all_feasible,
        index: int = 0,
    ) -> list[Push]:
        """Up to `count` feasible pushes (fewer when `max_tries` candidates run out). Tries are
        drawn and checked in batches of as many as are still missing: each batch holds only
        tries a one-by-one loop would draw, so the pushes and the random stream are its."""
        if count < 1:
            raise ValueError(f"count={count}: must be >= 1")
        cfg, g = self.cfg, self.grid
        occ = occupied_cells(belief, g, cfg, index)
        half = max(0, math.ceil(self.push.tool_width / 2 / g.voxel_size))
        outer = half + max(1, round(cfg.clearance / g.voxel_size))
        # Free rows in front of the shelf, so that front objects can be pushed from outside.
        pad = outer + 1
        occ = torch.cat([torch.zeros(occ.shape[0], pad, dtype=torch.bool), occ], dim=1)
        starts = torch.nonzero(frontier_cells(occ, half, outer)).numpy()
        targets = torch.nonzero(occ).numpy()
        if len(starts) == 0 or len(targets) == 0:
            return []
        to_world = np.array(g.origin[:2]) + (np.array([0.0, -pad]) + 0.5) * g.voxel_size
        out: list[Push] = []
        tries = 0
        while tries < cfg.max_tries and len(out) < count:
            n = min(count - len(out), cfg.max_tries - tries)
            batch = [self._draw(starts, targets, to_world) for _ in range(n)]
            tries += n
            batch = [p for p in batch if in_fan(p.direction, cfg.fan_deg)]
            out += [p for p, ok in zip(batch, feasible(batch) if batch else []) if ok]
        return out

    def _draw(self, starts: np.ndarray, targets: np.ndarray, to_world: np.ndarray) -> Push:
        """One random try: a frontier start, pointed at the nearest occupied cell with jitter,
        a uniform length."""
        cfg, g = self.cfg, self.grid
        s = starts[self.rng.randint(len(starts))]
        nearest = targets[np.argmin(((targets - s) ** 2).sum(1))]
        angle = math.atan2(*(nearest - s)[::-1]) + math.radians(
            self.rng.uniform(-1, 1) * cfg.jitter_deg
        )
        start = to_world + s * g.voxel_size
        return Push(
            (float(start[0]), float(start[1])),
            (math.cos(angle), math.sin(angle)),
            float(self.rng.uniform(self.push.min_length, self.push.max_length)),
        )
