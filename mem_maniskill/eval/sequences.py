"""`mem record-sequences`: the planners' own episodes as training data of the observation CNABU.

The shipped observation CNABU learned from random and fixed-set views of a scene, at most 24
updates in a row; the planners ask it for 40, chosen by themselves (near-repeats, views of
the same region), and their maps drift. This job runs the planners' episodes on scenes of a
split (by default its hard ones, as the benchmark's) with the current weights and stores, per
episode, the evidence of every frame it fused and the exact ground truth, in the format of
`mem generate` (`cnabu.data`): `mem train-cnabu --model obs --sequence 40` trains on them as
they are, and a rerun with the retrained weights is the next round of a DAgger-like loop.

Only view-only methods: a record holds one static scene, and a pushing episode's scene
changes mid-sequence. One shard per episode, atomic; the run resumes, refuses a folder made
with other settings, and the folder belongs to one run at a time (OUT/.lock).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm import tqdm

from mem_maniskill.cnabu.data import (
    SceneRecord,
    ShardCounts,
    finished_shards,
    refuse_other_config,
    shard_counts,
    write_dataset_manifest,
    write_shard,
)
from mem_maniskill.cnabu.inference import load_observation_updater
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.envs.config import ShelfTaskConfig
from mem_maniskill.eval.episode import (
    GroundTruthScorer,
    check_budget,
    check_inputs,
    scored_episode,
)
from mem_maniskill.eval.hardness import hard_seeds
from mem_maniskill.fileio import config_json, output_lock
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.parallel import unordered_map
from mem_maniskill.planning.loop import EpisodeConfig, StepContext, get_method


@dataclass
class RecordSequencesConfig:
    """`mem record-sequences`: planner episodes -> HDF5 shards + manifest (`mem generate`'s
    format)."""

    out: Path = Path("runs/data/sequences")
    split: Literal["train", "val", "test"] = "train"
    scenes: int = 20
    """Scenes of the split: its first ones, or with `hard_scenes` its first hard ones."""
    hard_scenes: bool = True
    """Only scenes that pass the hardness filter (`mem scenes-hard`), as the benchmark's."""
    hardness_cache: Path | None = None
    """JSON of per-scene hardness records: a rerun reads the scenes' from it."""
    methods: tuple[str, ...] = ("pomdp-cnabu-view", "rl-cnabu-view")
    """View-only methods (`mem eval-planning --methods`)."""
    budget: int = 40
    workers: int = 1
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    """The episodes' settings (`--episode.obs-weights W`: the weights of this round)."""

    def validate(self) -> None:
        if self.scenes < 1 or self.workers < 1:
            raise ValueError(f"scenes={self.scenes}, workers={self.workers}: must be >= 1")
        if not self.methods:
            raise ValueError("methods: need at least one")
        for m in self.methods:
            if get_method(m).pushes != "none":
                raise ValueError(
                    f"methods: {m!r} pushes; only view-only methods are recorded (a record "
                    "holds one static scene)"
                )
        check_budget(self.budget)
        self.episode.validate()
        check_inputs(self.methods, self.episode)

    def identity(self) -> dict:
        """What the data depends on: a folder holds the data of one identity."""
        d = config_json(self)
        for k in ("out", "workers", "hardness_cache"):
            d.pop(k)
        return d


class _Frames:
    """`on_step` of a view-only episode: the evidence of every frame it fused, as numpy
    arrays, and each view's (position, target)."""

    def __init__(self) -> None:
        self.occupied: list[np.ndarray] = []
        self.free: list[np.ndarray] = []
        self.semantic: list[np.ndarray] = []
        self.actions: list[list[float]] = []

    def __call__(self, ctx: StepContext) -> None:
        ev = ctx.evidence
        if ev is None:
            return
        self.occupied.append(ev.occupied[0].cpu().numpy())
        self.free.append(ev.free[0].cpu().numpy())
        self.semantic.append(ev.semantic[0].cpu().numpy().astype(np.int8))
        self.actions.append([*ctx.step.position, *ctx.step.target])


def record_episode(seed: int, method: str, cfg: RecordSequencesConfig) -> SceneRecord:
    """One planner episode of scene `seed` as a `SceneRecord`: the evidence of its frames in
    the order it fused them, the ground truth it was scored against, the views' (position,
    target)."""
    torch.set_num_threads(1)
    from mem_maniskill.envs.shelf_env import make_shelf_env

    env = make_shelf_env(  # as `scored_episode` makes it for `mem eval-planning`
        camera_width=cfg.episode.camera_width,
        camera_height=cfg.episode.camera_height,
        render_mode="rgb_array",
    )
    try:
        frames, scorer = _Frames(), GroundTruthScorer(env)
        scored_episode(seed, method, cfg.budget, cfg.episode, env, frames, scorer=scorer)
    finally:
        env.close()
    if not frames.occupied:
        raise RuntimeError(f"scene {seed}, {method}: the episode fused no frame")
    return SceneRecord(
        seed,
        scorer.truth.occupancy.numpy(),
        scorer.truth.semantics.numpy(),
        np.stack(frames.occupied),
        np.stack(frames.free),
        np.stack(frames.semantic),
        np.asarray(frames.actions, dtype=np.float32),
    )


def _record_job(
    job: tuple[Path, int, str, GridSpec, RecordSequencesConfig],
) -> tuple[str, ShardCounts]:
    path, seed, method, grid, cfg = job
    rec = record_episode(seed, method, cfg)
    write_shard(path, [rec], grid)
    return path.name, shard_counts([rec])


def record_sequences(cfg: RecordSequencesConfig) -> dict:
    """Record (or resume) the episodes into `cfg.out`; returns the manifest."""
    cfg.validate()
    task = ShelfTaskConfig.default()
    if cfg.hard_scenes:
        seeds = hard_seeds(cfg.split, cfg.scenes, task, cfg.hardness_cache)
    else:
        seeds = list(task.splits.range(cfg.split))[: cfg.scenes]
    out = Path(cfg.out)
    grid = load_observation_updater(cfg.episode.obs_weights).grid  # the episodes' grid
    with output_lock(out):
        refuse_other_config(out, cfg.identity())
        jobs = [(out / f"{m}_{s}.h5", s, m, grid, cfg) for m in cfg.methods for s in seeds]
        shards = {j[0].name: [j[1]] for j in jobs}
        counts: dict[str, ShardCounts] = finished_shards([j[0] for j in jobs], "record-sequences")
        todo = [j for j in jobs if j[0].name not in counts]
        start = time.time()

        def manifest() -> dict:
            return write_dataset_manifest(
                out, cfg.split, grid, NUM_CLASSES, cfg.identity(), shards, counts,
                time.time() - start,
            )  # fmt: skip

        with tqdm(total=len(todo), desc="record-sequences", unit="episode") as bar:
            for name, n in unordered_map(_record_job, todo, cfg.workers):
                counts[name] = n
                bar.update(1)
                manifest()
        return manifest()
