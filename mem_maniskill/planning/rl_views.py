"""RL-CNABU-View: the trained SAC policy as a view proposer of the mapping loop.

The proposer keeps the agent's observation of the episode (the height maps the executed views
observed and their normalised actions, as in MEM-ShelfNBV-v1) and queries the policy on the
current belief: its deterministic action is the first candidate (with `RepeatAvoidance` on:
the first of a batch of the policy's samples that repeats no executed view, when the
deterministic one does); when the arm cannot reach it, the next candidates are samples of the
policy's own action distribution. `view_for` gives the policy's view for any belief (a push's
predicted one, for VIG_push).
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np
import torch

from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.geometry.views import ViewSpace
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import Evidence
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.planning.proposers import RepeatAvoidance, ViewCandidate
from mem_maniskill.rl.observation import (
    History,
    NBVObsConfig,
    evidence_heights,
    observation,
    observation_space,
)
from mem_maniskill.rl.policy import NBVPolicy, load_sac


def draw_stream(seed: int, step: int) -> torch.Generator:
    """The policy's sample stream at `step` of the episode of `seed`: numpy's SeedSequence
    hashes the pair into 64 bits, so distinct pairs give unrelated streams."""
    state = np.random.SeedSequence([seed, step]).generate_state(1, np.uint64)[0]
    return torch.Generator().manual_seed(int(state))


class RLViews:
    """Views of a trained NBV policy (one per step, plus samples while unreachable)."""

    name = "rl"
    counts_unreachable = True

    def __init__(
        self,
        shelf: ShelfGeometry,
        grid: GridSpec,
        policy_path: str | os.PathLike,
        obs: NBVObsConfig | None = None,
        space: ViewSpace | None = None,
        repeats: RepeatAvoidance | None = None,
        seed: int = 0,
    ):
        """`seed`: the episode's; the samples of its k-th view come from a stream seeded by
        (seed, k), so extra queries (VIG_push on predicted beliefs) never change later views."""
        self.shelf, self.grid = shelf, grid
        self.seed = seed
        self.repeats = repeats or RepeatAvoidance()
        self.repeats.validate("repeats.")
        self.executed: list[ViewCandidate] = []
        self.failed_attempts = 0
        self.obs = obs or NBVObsConfig()
        self.space = space or ViewSpace()
        expected = observation_space(grid.shape[:2], self.obs.history)
        self.policy = NBVPolicy(load_sac(policy_path, expected=expected))
        self.history = History.empty(1, grid.shape[:2], self.obs.history, "cpu")
        self._actions: dict[int, torch.Tensor] = {}

    def _observe(self, belief: Belief) -> dict[str, torch.Tensor]:
        return observation(belief.to("cpu"), self.history, self.obs)

    def action(self, belief: Belief) -> torch.Tensor:
        """The policy's action [6] on a belief (batch index 0): the deterministic one, or
        with `RepeatAvoidance` on and that one a repeat, the first sample that is not."""
        return self._first(self._observe(belief), self._stream())

    def _stream(self) -> torch.Generator:
        """The sample stream of the next view: seeded by the episode seed and the step."""
        return draw_stream(self.seed, len(self.executed) + self.failed_attempts)

    def _first(self, obs: dict[str, torch.Tensor], stream: torch.Generator) -> torch.Tensor:
        action = self.policy.act(obs)[0]
        if self.repeats.policy_samples == 0 or not self._repeat(action[None])[0]:
            return action
        drawn = self.policy.draws(obs, self.repeats.policy_samples, stream)
        fresh = torch.nonzero(~self._repeat(drawn)).flatten()
        return drawn[int(fresh[0])] if len(fresh) else action

    def _repeat(self, actions: torch.Tensor) -> torch.Tensor:
        """[B] whether each action's view repeats an executed one."""
        p, t = self.space.to_world(actions, self.shelf)
        return self.repeats.repeats(p, t, self.executed)

    def view_for(self, belief: Belief) -> tuple[torch.Tensor, torch.Tensor]:
        """Camera position [3] and target [3] the policy chooses on `belief`."""
        p, t = self.space.to_world(self.action(belief)[None], self.shelf)
        return p[0], t[0]

    def candidates(self, belief: Belief, exclude: set[int]) -> Iterator[ViewCandidate]:
        obs, stream = self._observe(belief), self._stream()
        action = self._first(obs, stream)
        while True:
            p, t = self.space.to_world(action[None], self.shelf)
            cand = ViewCandidate(p[0], t[0])
            self._actions[id(cand)] = action
            yield cand
            action = self.policy.sample(obs, stream)[0]

    def observed(self, view: ViewCandidate, evidence: Evidence) -> None:
        """Record an executed view: its height map and action enter the history."""
        action = self._action_of(view)
        self.executed.append(view)
        seen = torch.ones(1, dtype=torch.bool, device=evidence.occupied.device)
        heights = evidence_heights(evidence, seen).cpu()
        self.history.push(heights, action[None].clamp(-1, 1))

    def unreached(self, view: ViewCandidate) -> None:
        """Record a failed attempt at the policy's own view: an empty height map and its
        action enter the history, as MEM-ShelfNBV-v1 records an infeasible view."""
        action = self._action_of(view)
        self.failed_attempts += 1
        self.history.push(torch.zeros(1, *self.grid.shape[:2]), action[None].clamp(-1, 1))

    def _action_of(self, view: ViewCandidate) -> torch.Tensor:
        """The action [6] a proposed view came from (else the view's own); forgets the step's."""
        action = self._actions.pop(id(view), None)
        if action is None:
            action = self.space.to_action(view.position, view.target, self.shelf)[0]
        self._actions.clear()
        return action
