"""A scored mapping episode: `run_episode` with the map metrics against the true scene.

The planning loop never sees the ground truth; `GroundTruthScorer` is what eval hands it. The
truth is rebuilt from the env's current scene (`MEMShelfEnv.scene_ground_truth`) when the loop
says the scene changed (at reset and after each push), not after views: camera moves do not
move objects.
"""

from __future__ import annotations

from collections.abc import Callable

from mem_maniskill.envs.shelf_env import make_shelf_env
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import GroundTruth
from mem_maniskill.mapping.metrics import map_metrics
from mem_maniskill.planning.loop import (
    EpisodeConfig,
    EpisodeLog,
    Method,
    StepContext,
    check_episode,
    run_episode,
)


class GroundTruthScorer:
    """`planning.loop.Scorer` of a MEM-Shelf-v1 env: `map_metrics` against its current scene."""

    def __init__(self, env):
        self.u = env.unwrapped
        self.truth: GroundTruth | None = None
        """The ground truth the last step was scored against (video panels draw it)."""

    def scene_changed(self, grid: GridSpec) -> None:
        self.truth = self.u.scene_ground_truth(grid)

    def __call__(self, belief: Belief) -> dict[str, float]:
        if self.truth is None:
            raise RuntimeError("GroundTruthScorer: scene_changed(grid) was never called")
        return map_metrics(belief.to("cpu"), self.truth)


def scored_episode(
    seed: int,
    method: str | Method,
    budget: int = 40,
    config: EpisodeConfig | None = None,
    env=None,
    on_step: Callable[[StepContext], None] | None = None,
    on_waypoint: Callable[[int], None] | None = None,
    trial: int = 0,
    scorer: GroundTruthScorer | None = None,
) -> EpisodeLog:
    """`run_episode` scored against the ground truth on `env` (one is made at the config's
    camera size, and closed, when none is given; `scorer` defaults to the env's)."""
    _, cfg, _ = check_episode(seed, method, budget, config, trial)
    own_env = env is None
    if own_env:
        env = make_shelf_env(
            camera_width=cfg.camera_width, camera_height=cfg.camera_height, render_mode="rgb_array"
        )
    try:
        scorer = scorer or GroundTruthScorer(env)
        return run_episode(env, seed, method, budget, cfg, on_step, on_waypoint, trial, scorer)
    finally:
        if own_env:
            env.close()
