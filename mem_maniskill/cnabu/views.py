"""The view sequence of CNABU data and of the belief evaluations: a seeded mix of random
actions of the RL view space and views of the fixed set, visited until enough are feasible."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from mem_maniskill.geometry.views import RandomViewProposer, ViewSpace, fixed_views
from mem_maniskill.mapping.fusion import Evidence, FusionConfig
from mem_maniskill.mapping.grid import GridSpec


@dataclass(frozen=True)
class ViewSequence:
    """Which views a scene's sequence tries."""

    views: int = 12
    """Feasible views per scene."""
    random_fraction: float = 0.5
    """Share of views drawn from the continuous action space (the rest from the fixed set)."""
    max_tries: int = 60
    """Camera poses tried per scene before giving up on reaching `views`."""
    seed_offset: int = 7919
    """The fixed-or-random choices of scene `seed` are seeded with seed + this (the random
    actions themselves with the seed)."""


def view_candidates(
    seed: int, seq: ViewSequence, shelf
) -> list[tuple[np.ndarray, torch.Tensor, torch.Tensor]]:
    """The deterministic list of (action, position, target) tried for a scene."""
    rng = np.random.RandomState(seed + seq.seed_offset)
    proposer = RandomViewProposer(seed)
    space = ViewSpace()
    fpos, ftgt = fixed_views(shelf)
    out = []
    for _ in range(seq.max_tries):
        if rng.rand() < seq.random_fraction:
            a = proposer.propose()
            p, t = space.to_world(a, shelf)
            out.append((a[0].numpy(), p[0], t[0]))
        else:
            i = rng.randint(len(fpos))
            a = space.to_action(fpos[i], ftgt[i], shelf)[0].clamp(-1, 1)
            out.append((a.numpy(), fpos[i], ftgt[i]))
    return out


def observed_views(
    u, seed: int, seq: ViewSequence, grid: GridSpec, device: str = "cpu"
) -> Iterator[tuple[np.ndarray, Evidence]]:
    """Move the camera of env `u` (unwrapped) through the scene's candidate views; yield
    (action, evidence) of the first `seq.views` feasible ones."""
    fusion = FusionConfig(near=u.task_config.camera.near, far=u.task_config.camera.far)
    done = 0
    for action, position, target in view_candidates(seed, seq, u.task_config.shelf):
        if done == seq.views:
            return
        if u.move_camera(position[None], target[None])[0].feasible:
            done += 1
            yield action, u.observe(grid, fusion, device)
