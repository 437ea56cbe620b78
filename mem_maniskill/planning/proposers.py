"""View proposers: the interface through which every view planner plugs into the mapping loop.

A proposer yields candidate views for the current belief, best first; the loop executes the
first one the arm can reach. `RandomViews` is the Random-View baseline (uniform actions of the
6D space); `POMDPViews` is POMDP-CNABU-View (Marques et al.): a greedy search over the 300
fixed views by the two-step value VIG(v1) + max_v2 VIG(v2 | v1 seen). The learned policy
(`planning.rl_views.RLViews`) plugs in the same way; `observed` tells a proposer what an
executed view saw (the policy keeps its history of height maps).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import torch
import torch.nn.functional as F

from mem_maniskill.geometry.camera import look_at_pose
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.geometry.views import ViewSpace, fixed_views, random_views, view_separation
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import Evidence
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.planning.vig import VIGConfig, VoxelWeight, entropy, gain_inputs, visibility


@dataclass
class ViewCandidate:
    """A proposed view: camera position and look-at target (world, m), and its scores."""

    position: torch.Tensor
    target: torch.Tensor
    index: int | None = None
    """Index in the fixed view set, if it is one of those."""
    gain: float | None = None
    """One-step VIG under the proposer's ray-casting config."""
    value: float | None = None
    """The value the proposer ranked by (two-step VIG for POMDPViews)."""


@dataclass
class RepeatAvoidance:
    """Avoiding near-repeat views: a view within `distance_m` and `angle_deg` of one executed
    earlier in the episode is a revisit, which adds little to the map (the results pages in
    docs/results/ measure it), and planners make many: a learned policy sees only its last
    N_hist views, and the fixed set's VIG ranks the neighbours of a good view next to it."""

    policy_samples: int = 32
    """View policies (RL methods): when the policy's view is a repeat, the first of this many
    draws of its own action distribution that is not (the policy's view when none); 0: off."""
    fixed_set: bool = False
    """POMDP view ranking: propose the views that repeat none executed first, in VIG order,
    then the repeats (False: the ranking as it is)."""
    distance_m: float = 0.1
    """Camera positions closer than this (m) ..."""
    angle_deg: float = 15.0
    """... with view directions within this angle (deg) are a repeat."""

    def validate(self, prefix: str = "") -> None:
        if self.policy_samples < 0:
            raise ValueError(f"{prefix}policy_samples={self.policy_samples}: must be >= 0")
        if self.distance_m <= 0:
            raise ValueError(f"{prefix}distance_m={self.distance_m}: must be > 0")
        if not 0 < self.angle_deg <= 180:
            raise ValueError(f"{prefix}angle_deg={self.angle_deg}: allowed (0, 180]")

    def repeats(
        self, position: torch.Tensor, target: torch.Tensor, past: list[ViewCandidate]
    ) -> torch.Tensor:
        """[B] whether each view (positions [B, 3], targets [B, 3]) repeats one of `past`."""
        if not past:
            return torch.zeros(position.shape[0], dtype=torch.bool)
        p_old = torch.stack([v.position for v in past]).float()
        d_old = F.normalize(torch.stack([v.target for v in past]).float() - p_old, dim=-1)
        d_new = F.normalize(target.float() - position.float(), dim=-1)
        distance, angle = view_separation(position.float(), d_new, p_old, d_old)
        return ((distance < self.distance_m) & (angle < math.radians(self.angle_deg))).any(dim=1)


class ViewProposer(Protocol):
    name: str
    counts_unreachable: bool
    """Whether a step whose candidates are all out of reach is a failed attempt (the step
    counts, nothing is observed, `unreached` is told) rather than the end of the episode."""

    def candidates(self, belief: Belief, exclude: set[int]) -> Iterator[ViewCandidate]:
        """Views for `belief`, best first; `exclude`: fixed-set indices not to propose."""
        ...

    def observed(self, view: ViewCandidate, evidence: Evidence) -> None:
        """Called after a proposed view was executed, with what it observed."""
        ...

    def unreached(self, view: ViewCandidate) -> None:
        """Called (when `counts_unreachable`) after a failed attempt at `view`, the first
        candidate of a step none of whose candidates was reachable."""
        ...


class RandomViews:
    """Random-View: uniform actions in [-1, 1]^6, mapped to the camera and target boxes."""

    name = "random"
    counts_unreachable = False

    def __init__(self, shelf: ShelfGeometry, seed: int, space: ViewSpace | None = None):
        self.stream = random_views(shelf, seed, space)

    def candidates(self, belief: Belief, exclude: set[int]) -> Iterator[ViewCandidate]:
        for p, t in self.stream:
            yield ViewCandidate(p, t)

    def observed(self, view: ViewCandidate, evidence: Evidence) -> None:
        """Random views remember nothing."""

    def unreached(self, view: ViewCandidate) -> None:
        """Not called: an episode without a reachable random view ends."""


def two_step_values(
    p_occ: torch.Tensor,
    poses: torch.Tensor,
    grid: GridSpec,
    cfg: VIGConfig,
    lookahead: bool,
    weight: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(one-step gains [V], values [V]) of the views for one occupancy map [X, Y, Z] with
    per-voxel weights h (`weight` [X, Y, Z]; default the entropy of p_occ).

    The two-step value adds the best second view's gain with the first view's expected
    visibility counted as known: G2[i, j] = sum_n h_n (1 - vis_i,n) vis_j,n, i.e. one matrix
    product over the views' visibility maps.
    """
    vis = visibility(p_occ, poses, grid, cfg).flatten(1)  # [V, N]
    h = (entropy(p_occ) if weight is None else weight).flatten()
    g1 = vis @ h
    if not lookahead:
        return g1, g1
    second = g1[None, :] - (vis * h) @ vis.T
    second.fill_diagonal_(float("-inf"))
    return g1, g1 + second.amax(dim=1).clamp(min=0)


class POMDPViews:
    """POMDP-CNABU-View: greedy over the fixed set with a two-step look-ahead."""

    name = "pomdp"
    counts_unreachable = False

    def __init__(
        self,
        shelf: ShelfGeometry,
        grid: GridSpec,
        cfg: VIGConfig,
        lookahead: bool = True,
        weight: VoxelWeight = "entropy",
        repeats: RepeatAvoidance | None = None,
    ):
        self.grid = grid
        self.cfg = cfg
        self.lookahead = lookahead
        self.weight = weight
        self.repeats = repeats or RepeatAvoidance()
        self.executed: list[ViewCandidate] = []
        self.position, self.target = fixed_views(shelf)
        self.poses = look_at_pose(self.position, self.target)

    def candidates(self, belief: Belief, exclude: set[int]) -> Iterator[ViewCandidate]:
        p, h = (x[0] for x in gain_inputs(belief, self.weight))
        poses = self.poses.to(p.device)
        g1, value = two_step_values(p, poses, self.grid, self.cfg, self.lookahead, h)
        g1, value = g1.cpu(), value.cpu()
        order = [i for i in torch.argsort(value, descending=True).tolist() if i not in exclude]
        if self.repeats.fixed_set and self.executed and order:
            again = self.repeats.repeats(self.position[order], self.target[order], self.executed)
            order = [i for _, i in sorted(zip(again.tolist(), order), key=lambda r: r[0])]
        for i in order:
            yield ViewCandidate(self.position[i], self.target[i], i, float(g1[i]), float(value[i]))

    def observed(self, view: ViewCandidate, evidence: Evidence) -> None:
        """Remember the executed view (repeat avoidance; the loop tracks visited indices)."""
        self.executed.append(view)

    def unreached(self, view: ViewCandidate) -> None:
        """Not called: the ranking of an unchanged belief is the same, so the episode ends."""
