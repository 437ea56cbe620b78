"""Privileged pushes and post-push maps: the simulator's object poses, which no mapping
method sees, for training data, model-free evaluation and analysis.

`start_behind` places the tool behind an object, `privileged_push` executes a random feasible
push against a random front object (lengths and directions within the task's push limits,
`PushConfig.min_length`/`max_length`, `FAN_DEG`). `scene_parts` snapshots the object parts
before a push and `oracle_post_push_belief` moves a belief by the objects' true motions since
(`mapping.post_push.true_motion_belief`): the "oracle" post-push belief, an analysis bound.
`map_object_motions` gives the map's own objects (the rollout's boxes) the true motions of
the objects they stand for: the rollout with exact physics, which splits what the rollout
loses into its objects and its motions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mem_maniskill.envs.pushing import PushResult
from mem_maniskill.geometry.push import FAN_DEG, fan_direction
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import Primitives
from mem_maniskill.mapping.post_push import object_motions, true_motion_belief


@dataclass(frozen=True)
class PrivilegedPushConfig:
    """Sampling of privileged pushes."""

    reach: float = 0.03
    """The push starts this far beyond the object's largest half extent (m)."""
    depth_scale: float = 0.1
    """Objects are drawn with weight exp(-depth into the shelf / this) (m): front objects
    are the reachable ones."""
    seed_offset: int = 104729
    """The push stream of scene `seed` is seeded with seed + this (independent of its views)."""

    def rng(self, seed: int) -> np.random.RandomState:
        """The random stream of the privileged pushes of scene `seed`."""
        return np.random.RandomState(seed + self.seed_offset)


def start_behind(
    obj: dict, direction: np.ndarray, cfg: PrivilegedPushConfig = PrivilegedPushConfig()
) -> np.ndarray:
    """Push start (x, y) for pushing `obj` (a `scene_objects()` entry) along the unit
    `direction`: `cfg.reach` beyond its largest half extent, on the side it is pushed from."""
    reach = max(obj["size"][:2]) / 2 + cfg.reach
    return np.asarray(obj["position"][:2]) - reach * direction


def privileged_push(
    u, rng: np.random.RandomState, tries: int, cfg: PrivilegedPushConfig = PrivilegedPushConfig()
) -> PushResult | None:
    """Execute a random feasible push against a random object of env `u` (unwrapped), front
    objects more likely; None if none of `tries` candidates was feasible."""
    objects = u.scene_objects()
    depth = np.array([o["position"][1] for o in objects]) - u.task_config.shelf.front_y
    weight = np.exp(-np.clip(depth, 0, None) / cfg.depth_scale)
    limits = u.push_config
    for _ in range(tries):
        o = objects[rng.choice(len(objects), p=weight / weight.sum())]
        d = fan_direction(rng.uniform(*FAN_DEG))
        start = start_behind(o, d, cfg)
        length = rng.uniform(limits.min_length, limits.max_length)
        if u.push_feasible(start, d, length):
            return u.execute_push(start, d, length)[0]
    return None


def scene_parts(u, env_index: int = 0) -> Primitives:
    """The object parts of env `u` (unwrapped) as they are now: exact geometry and poses."""
    return Primitives(**{k: v.clone() for k, v in u.object_primitives(env_index).items()})


def oracle_post_push_belief(
    u, belief: Belief, grid: GridSpec, before: Primitives, env_index: int = 0
) -> Belief:
    """`belief` (the map before a push) with each object's cells moved by its true rigid
    motion from `before` (`scene_parts` taken before the push) to now."""
    motions = object_motions(before, scene_parts(u, env_index))
    return true_motion_belief(belief, grid, before, motions)


def map_object_motions(
    boxes: Primitives, before: Primitives, truth: torch.Tensor, reach: float
) -> torch.Tensor:
    """Privileged: [N + 1, 4, 4] (row = the map box's instance id, row 0 the identity) for
    each of the map's boxes (`envs.rollout.map_boxes`) the true motion (`truth`, the
    `object_motions` of the parts `before` the push, an object's parts in a row, its base
    first) of the object of its label whose base centre is nearest its centre, within
    `reach` (m); the identity where there is none."""
    out = torch.eye(4).repeat(int(boxes.instance.max()) + 1 if len(boxes) else 1, 1, 1)
    first = torch.ones(len(before), dtype=torch.bool)
    first[1:] = before.instance[1:] != before.instance[:-1]
    bases, centres = before.instance[first], before.pose[first, :2, 3]
    labels = before.label[first]
    for r in range(len(boxes)):
        same = labels == boxes.label[r]
        if not same.any():
            continue
        d = (centres[same] - boxes.pose[r, :2, 3]).norm(dim=-1)
        if float(d.min()) <= reach:
            out[boxes.instance[r]] = truth[bases[same][d.argmin()]]
    return out
