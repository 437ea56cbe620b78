"""`mem generate`: CNABU training data from the real task, in parallel worker processes.

Each scene of a split (seeds from `tasks/shelf.yaml`) is reset, then the camera visits a
sequence of feasible views, a mix of random actions of the RL view space and views of the
fixed set; each view's evidence (classical sensor model) and the exact ground truth are
stored. With `--pushes K`, K random feasible pushes follow, each executed from the state the
views left (restored before every push), with what it swept and the ground truth after it;
with `--post-views M` also the evidence of M feasible views of the scene after each push (the
observation CNABU learns to map on from a post-push belief).
Shards are atomic and the run resumes where it stopped (a damaged shard is made again); the
folder belongs to one run at a time (OUT/.lock).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm import tqdm

from mem_maniskill.cnabu.data import (
    PushRecord,
    SceneRecord,
    ShardCounts,
    ViewEvidence,
    finished_shards,
    refuse_other_config,
    shard_counts,
    write_dataset_manifest,
    write_shard,
)
from mem_maniskill.cnabu.views import ViewSequence, observed_views
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.envs.config import ShelfTaskConfig
from mem_maniskill.envs.privileged import PrivilegedPushConfig, privileged_push
from mem_maniskill.envs.pushing import PUSH_MECHANICS
from mem_maniskill.fileio import output_lock
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.parallel import WorkerDied, connect_ray, unordered_map


@dataclass
class GenerateConfig:
    """`mem generate`: scenes of one split -> HDF5 shards + manifest."""

    split: Literal["train", "val", "test"] = "train"
    scenes: int = 100
    """Number of scenes, the first seeds of the split's range."""
    out: Path = Path("data/cnabu/train")
    workers: int = 2
    """Worker processes (one env each), or the CPUs of a `--ray local` instance."""
    ray: str | None = None
    """Generate each shard as a Ray task: a cluster address, 'auto' or 'local' (see
    `mem_maniskill.parallel.connect_ray`); --out must be on a filesystem all nodes share."""
    views: int = 12
    """Feasible views per scene."""
    random_fraction: float = 0.5
    """Share of views drawn from the continuous action space (the rest from the fixed set)."""
    max_tries: int = 60
    """Camera poses tried per scene before giving up on reaching `views`."""
    grid: Literal["paper", "coarse"] = "coarse"
    camera_width: int = 320
    camera_height: int = 240
    scenes_per_shard: int = 10
    pushes: int = 0
    """Physical pushes per scene after the views (0: view data only), each executed from the
    same pre-push state: K push samples share one pre-push belief."""
    push_tries: int = 30
    """Random push candidates tried per push before that push is given up."""
    post_views: int = 0
    """Feasible views of the scene after each push (needs `pushes`; 0: none). They follow a
    view sequence of their own per push (seeded with `post_view_seed`)."""

    def validate(self) -> None:
        if self.scenes < 1:
            raise ValueError(f"scenes={self.scenes}: must be >= 1")
        if self.workers < 1:
            raise ValueError(f"workers={self.workers}: must be >= 1")
        if self.views < 1 or self.max_tries < self.views:
            raise ValueError(
                f"views={self.views}, max_tries={self.max_tries}: need 1 <= views <= max_tries"
            )
        if self.pushes < 0:
            raise ValueError(f"pushes={self.pushes}: must be >= 0")
        if self.post_views < 0 or (self.post_views and not self.pushes):
            raise ValueError(f"post_views={self.post_views}: must be >= 0, and 0 without pushes")
        if self.post_views > self.max_tries:
            raise ValueError(f"post_views={self.post_views}: at most max_tries={self.max_tries}")
        if self.push_tries < 1:
            raise ValueError(f"push_tries={self.push_tries}: must be >= 1")
        if not 0.0 <= self.random_fraction <= 1.0:
            raise ValueError(f"random_fraction={self.random_fraction}: allowed 0..1")

    def view_sequence(self) -> ViewSequence:
        return ViewSequence(self.views, self.random_fraction, self.max_tries)

    def identity(self) -> dict:
        """Fields that must match for a resumed run to extend the same dataset (the pushes per
        scene K among them, and the push mechanics' version for push data)."""
        d = asdict(self)
        for k in ("out", "workers", "ray", "scenes"):
            d.pop(k)
        if not self.post_views:  # datasets made before the field existed resume
            d.pop("post_views")
        if self.pushes:
            d["push_mechanics"] = PUSH_MECHANICS
        return d


_ENV = None


def _worker_env(cfg: GenerateConfig):
    global _ENV
    if _ENV is None:
        torch.set_num_threads(1)
        from mem_maniskill.envs.shelf_env import make_shelf_env

        _ENV = make_shelf_env(camera_width=cfg.camera_width, camera_height=cfg.camera_height)
    return _ENV


def generate_scene(seed: int, cfg: GenerateConfig) -> SceneRecord:
    """Reset scene `seed`, visit views until `cfg.views` are feasible, execute `cfg.pushes`
    pushes from the state after them; return the record."""
    env = _worker_env(cfg)
    u = env.unwrapped
    env.reset(seed=seed)
    grid = GridSpec.preset(cfg.grid, u.task_config.shelf.interior_min)
    gt = u.scene_ground_truth(grid)
    views = views_of(u, seed, cfg.view_sequence(), grid)
    if views is None:
        raise RuntimeError(f"scene {seed}: no feasible view in {cfg.max_tries} tries")
    post = replace(cfg.view_sequence(), views=cfg.post_views) if cfg.post_views else None
    pushes = pushes_from_state(env, seed, cfg.pushes, cfg.push_tries, grid, post)
    return SceneRecord(
        seed,
        gt.occupancy.numpy(),
        gt.semantics.numpy(),
        views.occupied,
        views.free,
        views.semantic,
        views.actions,
        pushes,
    )


def pushes_from_state(
    env, seed: int, count: int, tries: int, grid: GridSpec, post: ViewSequence | None = None
) -> list[PushRecord]:
    """`count` random pushes (`random_push`), each executed from the current state of scene
    `seed`, restored before every push (`restore_scene`), and with `post` the views of the
    scene after it; the pushes that found no feasible candidate in `tries` are left out.
    Deterministic per seed."""
    if count == 0:
        return []
    from mem_maniskill.envs.shelf_env import restore_scene

    state = env.unwrapped.get_state_dict()
    rng = PrivilegedPushConfig().rng(seed)
    out = []
    for k in range(count):
        restore_scene(env, seed, state)
        push = random_push(env.unwrapped, rng, tries, grid)
        if push is not None:
            if post is not None:  # None when the scene after the push allows no view
                push.views_after = views_of(env.unwrapped, post_view_seed(seed, k), post, grid)
            out.append(push)
    return out


def post_view_seed(seed: int, push: int) -> int:
    """The view-sequence seed of the views after push `push` of scene `seed` (distinct from
    the scene's own sequence and from the other pushes')."""
    return seed + (push + 1) * 1_000_003


def views_of(u, seed: int, seq: ViewSequence, grid: GridSpec) -> ViewEvidence | None:
    """The evidence of the feasible views of sequence `seed` from the current state (None:
    none was feasible)."""
    occ, free, sem, actions = [], [], [], []
    for action, ev in observed_views(u, seed, seq, grid):
        occ.append(ev.occupied[0].numpy())
        free.append(ev.free[0].numpy())
        sem.append(ev.semantic[0].numpy().astype(np.int8))
        actions.append(action)
    if not occ:
        return None
    return ViewEvidence(np.stack(occ), np.stack(free), np.stack(sem), np.stack(actions))


def random_push(u, rng: np.random.RandomState, tries: int, grid: GridSpec) -> PushRecord | None:
    """Execute a random feasible privileged push (`envs.privileged.privileged_push`) and record
    the scene after it; None if no candidate was feasible."""
    res = privileged_push(u, rng, tries)
    if res is None:
        return None
    after = u.scene_ground_truth(grid)
    return PushRecord(
        res.swept,
        after.occupancy.numpy(),
        after.semantics.numpy(),
        res.displacement.numpy(),
        res.collision,
    )


def _run_shard(job: tuple[Path, list[int], GenerateConfig]) -> tuple[str, ShardCounts]:
    path, seeds, cfg = job
    records = [generate_scene(s, cfg) for s in seeds]
    env = _worker_env(cfg)
    grid = GridSpec.preset(cfg.grid, env.unwrapped.task_config.shelf.interior_min)
    write_shard(path, records, grid)
    return path.name, shard_counts(records)


def generate(cfg: GenerateConfig) -> dict:
    """Generate (or resume) the dataset in `cfg.out`; returns the manifest."""
    cfg.validate()
    task = ShelfTaskConfig.default()
    seeds = list(task.splits.range(cfg.split))[: cfg.scenes]
    if len(seeds) < cfg.scenes:
        raise ValueError(f"scenes={cfg.scenes}: the {cfg.split} split has only {len(seeds)} seeds")
    out = Path(cfg.out)
    if cfg.ray is not None:
        connect_ray(cfg.ray, cfg.workers)
    with output_lock(out):
        refuse_other_config(out, cfg.identity())
        grid = GridSpec.preset(cfg.grid, task.shelf.interior_min)
        n = cfg.scenes_per_shard
        jobs = [
            (out / f"shard_{i // n:05d}.h5", seeds[i : i + n], cfg) for i in range(0, len(seeds), n)
        ]
        counts = finished_shards([j[0] for j in jobs], "generate")
        todo = [j for j in jobs if j[0].name not in counts]
        start = time.time()
        if todo:
            _run(out, cfg, grid, jobs, todo, counts, start)
        return _write_manifest(out, cfg, grid, jobs, counts, time.time() - start)


def _run(out: Path, cfg: GenerateConfig, grid: GridSpec, jobs, todo, counts, start) -> None:
    """The missing shards, the manifest rewritten after each."""
    with tqdm(
        total=sum(len(j[1]) for j in todo), desc=f"generate {cfg.split}", unit="scene"
    ) as bar:
        try:
            for name, shard in unordered_map(_run_shard, todo, cfg.workers, cfg.ray):
                counts[name] = shard
                bar.update(shard[0])
                _write_manifest(out, cfg, grid, jobs, counts, time.time() - start)
        except WorkerDied as e:
            lost = [f"{todo[i][0].name} (seeds {todo[i][1]})" for i in e.unfinished]
            raise RuntimeError(
                f"{e}: not written: {', '.join(lost)}. The finished shards are kept and a "
                "rerun resumes; a scene that crashes the simulator again needs another split "
                "range or scenes_per_shard 1 to find it"
            ) from e


def _write_manifest(
    out: Path, cfg: GenerateConfig, grid: GridSpec, jobs, counts, seconds: float
) -> dict:
    shards = {j[0].name: j[1] for j in jobs}
    return write_dataset_manifest(
        out, cfg.split, grid, NUM_CLASSES, cfg.identity(), shards, counts, seconds
    )
