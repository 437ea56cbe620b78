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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm import tqdm

from mem_maniskill.cnabu.data import (
    SceneRecord,
    read_manifest,
    read_shard,
    write_manifest,
    write_shard,
)
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.envs.config import ShelfTaskConfig
from mem_maniskill.eval.episode import check_budget, check_inputs, scored_episode
from mem_maniskill.eval.hardness import hard_seeds
from mem_maniskill.fileio import output_lock
from mem_maniskill.mapping.fusion import Evidence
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
        d = asdict(self)
        for k in ("out", "workers", "hardness_cache"):
            d.pop(k)
        d["methods"] = list(self.methods)
        return _jsonable(d)


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    return v


class _Frames:
    """`on_step` of an episode: the evidence of every frame it fused, as numpy arrays."""

    def __init__(self) -> None:
        self.grid: GridSpec | None = None
        self.occupied: list[np.ndarray] = []
        self.free: list[np.ndarray] = []
        self.semantic: list[np.ndarray] = []
        self.actions: list[list[float]] = []

    def __call__(self, ctx: StepContext) -> None:
        ev: Evidence | None = ctx.evidence
        self.grid = ctx.grid
        if ev is None:
            return
        self.occupied.append(ev.occupied[0].cpu().numpy())
        self.free.append(ev.free[0].cpu().numpy())
        self.semantic.append(ev.semantic[0].cpu().numpy().astype(np.int8))
        st = ctx.step  # a push's look on the way out: no camera pose of its own, zeros
        self.actions.append([*(st.position or [0.0] * 3), *(st.target or [0.0] * 3)])


def record_episode(
    seed: int, method: str, cfg: RecordSequencesConfig
) -> tuple[GridSpec, SceneRecord]:
    """One planner episode of scene `seed` as a `SceneRecord` on the episode's grid: the
    evidence of its frames in the order it fused them, the scene's ground truth, the views'
    (position, target)."""
    torch.set_num_threads(1)
    from mem_maniskill.envs.shelf_env import make_shelf_env

    env = make_shelf_env(  # as `scored_episode` makes it for `mem eval-planning`
        camera_width=cfg.episode.camera_width,
        camera_height=cfg.episode.camera_height,
        render_mode="rgb_array",
    )
    try:
        frames = _Frames()
        scored_episode(seed, method, cfg.budget, cfg.episode, env, on_step=frames)
        if frames.grid is None or not frames.occupied:
            raise RuntimeError(f"scene {seed}, {method}: the episode fused no frame")
        gt = env.unwrapped.scene_ground_truth(frames.grid)
    finally:
        env.close()
    return frames.grid, SceneRecord(
        seed,
        gt.occupancy.numpy(),
        gt.semantics.numpy(),
        np.stack(frames.occupied),
        np.stack(frames.free),
        np.stack(frames.semantic),
        np.asarray(frames.actions, dtype=np.float32),
    )


def _record_job(job: tuple[Path, int, str, RecordSequencesConfig]) -> tuple[str, int]:
    path, seed, method, cfg = job
    grid, rec = record_episode(seed, method, cfg)
    write_shard(path, [rec], grid)
    return path.name, rec.num_views


def record_sequences(cfg: RecordSequencesConfig) -> dict:
    """Record (or resume) the episodes into `cfg.out`; returns the manifest."""
    cfg.validate()
    task = ShelfTaskConfig.default()
    if cfg.hard_scenes:
        seeds = hard_seeds(cfg.split, cfg.scenes, task, cfg.hardness_cache)
    else:
        seeds = list(task.splits.range(cfg.split))[: cfg.scenes]
    out = Path(cfg.out)
    grid = GridSpec.preset("coarse", task.shelf.interior_min)
    with output_lock(out):
        _check_identity(out, cfg)
        jobs = [(out / f"{m}_{s}.h5", s, m, cfg) for m in cfg.methods for s in seeds]
        views = {j[0].name: _views_in(j[0]) for j in jobs if j[0].exists()}
        todo = [j for j in jobs if views.get(j[0].name) is None]
        start = time.time()
        with tqdm(total=len(todo), desc="record-sequences", unit="episode") as bar:
            for name, n in unordered_map(_record_job, todo, cfg.workers):
                views[name] = n
                bar.update(1)
                _write_manifest(out, cfg, grid, jobs, views, time.time() - start)
        return _write_manifest(out, cfg, grid, jobs, views, time.time() - start)


def _views_in(path: Path) -> int | None:
    """The views of a finished shard; None for a damaged one (it is recorded again)."""
    try:
        return read_shard(path)[1][0].num_views
    except (ValueError, OSError, IndexError):
        return None


def _check_identity(out: Path, cfg: RecordSequencesConfig) -> None:
    """Refuse a folder of sequences recorded with other settings."""
    try:
        old = read_manifest(out)
    except FileNotFoundError:
        return
    if old.get("config") != cfg.identity():
        raise ValueError(
            f"{out} holds sequences recorded with other settings {old.get('config')}; "
            "use a new --out"
        )


def _write_manifest(
    out: Path, cfg: RecordSequencesConfig, grid: GridSpec, jobs, views: dict, seconds: float
) -> dict:
    done = [j for j in jobs if views.get(j[0].name) is not None]
    manifest = {
        "split": cfg.split,
        "seeds": sorted({j[1] for j in done}),
        "grid": {k: np.asarray(v).tolist() for k, v in grid.to_dict().items()},
        "num_classes": NUM_CLASSES,
        "config": cfg.identity(),
        "shards": [j[0].name for j in done],
        "counts": {
            "scenes": len(done),
            "views": sum(views[j[0].name] for j in done),
            "pushes": 0,
            "post_views": 0,
            "shards_total": len(jobs),
        },
        "complete": len(done) == len(jobs),
        "seconds_this_run": round(seconds, 1),
    }
    write_manifest(out, manifest)
    return manifest
