"""View proposers: the interface through which every view planner plugs into the mapping loop.

A proposer yields candidate views for the current belief, best first; the loop executes the
first one the arm can reach. `RandomViews` is the Random-View baseline (uniform actions of the
6D space); `POMDPViews` is POMDP-CNABU-View (Marques et al.): a greedy search over the 300
fixed views by the two-step value VIG(v1) + max_v2 VIG(v2 | v1 seen). The learned policy
(`planning.rl_views.RLViews`) plugs in the same way; `observed` tells a proposer what an
executed view saw (the policy keeps its history of height maps).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import torch

from mem_maniskill.geometry.camera import look_at_pose
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.geometry.views import ViewSpace, fixed_views, random_views
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import Evidence
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.planning.vig import VIGConfig, entropy, visibility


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


class ViewProposer(Protocol):
    name: str

    def candidates(self, belief: Belief, exclude: set[int]) -> Iterator[ViewCandidate]:
        """Views for `belief`, best first; `exclude`: fixed-set indices not to propose."""
        ...

    def observed(self, view: ViewCandidate, evidence: Evidence) -> None:
        """Called after a proposed view was executed, with what it observed."""
        ...


class RandomViews:
    """Random-View: uniform actions in [-1, 1]^6, mapped to the camera and target boxes."""

    name = "random"

    def __init__(self, shelf: ShelfGeometry, seed: int, space: ViewSpace | None = None):
        self.stream = random_views(shelf, seed, space)

    def candidates(self, belief: Belief, exclude: set[int]) -> Iterator[ViewCandidate]:
        for p, t in self.stream:
            yield ViewCandidate(p, t)

    def observed(self, view: ViewCandidate, evidence: Evidence) -> None:
        """Random views remember nothing."""


def two_step_values(
    p_occ: torch.Tensor, poses: torch.Tensor, grid: GridSpec, cfg: VIGConfig, lookahead: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """(one-step gains [V], values [V]) of the views for one occupancy map [X, Y, Z].

    The two-step value adds the best second view's gain with the first view's expected
    visibility counted as known: G2[i, j] = sum_n h_n (1 - vis_i,n) vis_j,n, i.e. one matrix
    product over the views' visibility maps.
    """
    vis = visibility(p_occ, poses, grid, cfg).flatten(1)  # [V, N]
    h = entropy(p_occ).flatten()
    g1 = vis @ h
    if not lookahead:
        return g1, g1
    second = g1[None, :] - (vis * h) @ vis.T
    second.fill_diagonal_(float("-inf"))
    return g1, g1 + second.amax(dim=1).clamp(min=0)


class POMDPViews:
    """POMDP-CNABU-View: greedy over the fixed set with a two-step look-ahead."""

    name = "pomdp"

    def __init__(
        self, shelf: ShelfGeometry, grid: GridSpec, cfg: VIGConfig, lookahead: bool = True
    ):
        self.grid = grid
        self.cfg = cfg
        self.lookahead = lookahead
        self.position, self.target = fixed_views(shelf)
        self.poses = look_at_pose(self.position, self.target)

    def candidates(self, belief: Belief, exclude: set[int]) -> Iterator[ViewCandidate]:
        p = belief.occupancy_prob()[0]
        g1, value = two_step_values(p, self.poses.to(p.device), self.grid, self.cfg, self.lookahead)
        g1, value = g1.cpu(), value.cpu()
        for i in torch.argsort(value, descending=True).tolist():
            if i not in exclude:
                yield ViewCandidate(
                    self.position[i], self.target[i], i, float(g1[i]), float(value[i])
                )

    def observed(self, view: ViewCandidate, evidence: Evidence) -> None:
        """The ranking depends on the belief only (the loop tracks visited indices)."""
