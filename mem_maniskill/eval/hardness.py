"""Scene hardness: what no view of the fixed set sees, and the benchmark's filter on it.

The measure itself (`mapping.occlusion`) takes a ground truth and camera poses; this module
drives the env: the true scene (`MEMShelfEnv.scene_ground_truth`), ray-cast from the 300
views of the fixed set (`visibility`, `occlusion_rays`).

- `hidden_fraction`: hidden object cells / all object cells of the top-down map.
- `hidden_objects`: objects none of whose top-down cells (the columns whose top-most voxel is
  the object's, `GroundTruth.instances`) is seen. An object with no cell on the grid (off the
  board) is not counted.
- `hard`: hidden_objects >= the task's `scene.min_hidden_objects` (4: "more than 3 objects
  invisible from all fixed views", the original system's check_Hardness).

Scans (`hard_seeds`) stop casting a scene's views once it cannot be hard any more: their
verdicts are exact, the counts of scenes found not hard are upper bounds.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tqdm import tqdm

from mem_maniskill.envs.config import ShelfTaskConfig
from mem_maniskill.envs.layout import Placement
from mem_maniskill.envs.shelf_env import make_shelf_env
from mem_maniskill.fileio import config_from_dict, config_json, write_json_atomic
from mem_maniskill.geometry.camera import look_at_pose
from mem_maniskill.geometry.views import fixed_views
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import GroundTruth
from mem_maniskill.mapping.occlusion import hidden_cells, hidden_object_count, hidden_share
from mem_maniskill.planning.vig import VIGConfig, visibility

HARDNESS_GRID = "coarse"
"""Grid preset of the hardness measure (1 cm voxels)."""


def occlusion_rays() -> VIGConfig:
    """Rays of the hardness measure: every 4th pixel of the ray-cast camera (`VIGConfig.camera`);
    two views per chunk (the same result as larger chunks, ~3x faster on a CPU)."""
    return VIGConfig(stride=4, chunk=2)


def truth_hidden_cells(
    gt: GroundTruth, shelf, grid: GridSpec, cfg: VIGConfig | None = None, stop_below: int = 0
) -> torch.Tensor:
    """`mapping.occlusion.hidden_cells` of `gt` from the fixed view set of `shelf`."""
    cfg = cfg or occlusion_rays()
    poses = look_at_pose(*fixed_views(shelf))
    return hidden_cells(gt, poses, lambda occ, p: visibility(occ, p, grid, cfg), stop_below)


def hardness_grid(u) -> GridSpec:
    """The grid hidden shares are measured on (`HARDNESS_GRID` over the shelf of env `u`)."""
    return GridSpec.preset(HARDNESS_GRID, u.task_config.shelf.interior_min)


def scene_hidden_cells(
    u, grid: GridSpec, cfg: VIGConfig | None = None, env_index: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """(true semantics [X, Y], hidden [X, Y] bool) of the current scene of env `u`
    (unwrapped; sub-scene `env_index`)."""
    gt = u.scene_ground_truth(grid, env_index)
    return gt.semantics, truth_hidden_cells(gt, u.task_config.shelf, grid, cfg)


def scene_hidden_fraction(u, grid: GridSpec, cfg: VIGConfig | None = None) -> float:
    """Occlusion of the current scene of env `u`: `hidden_share` of its hidden cells."""
    return hidden_share(*scene_hidden_cells(u, grid, cfg))


@dataclass(frozen=True)
class SceneHardness:
    """The hardness of one settled scene (see the module docstring for each field)."""

    seed: int
    hidden_fraction: float
    hidden_objects: int
    num_objects: int
    hard: bool


def scene_hardness(
    env,
    seed: int,
    layout: list[Placement] | None = None,
    grid: GridSpec | None = None,
    cfg: VIGConfig | None = None,
    verdict_only: bool = False,
) -> SceneHardness:
    """Reset `env` to scene `seed` (or to the hand-made `layout`) and measure its hardness
    on `grid` (default: the coarse preset over the shelf).

    `verdict_only`: stop casting views once the scene cannot be hard (fast scans). `hard` is
    exact either way, and so is every field of a hard scene; of a scene found not hard,
    `hidden_objects` and `hidden_fraction` are then upper bounds."""
    u = env.unwrapped
    options = {"layout": layout, "reconfigure": True} if layout is not None else None
    env.reset(seed=seed, options=options)
    grid = grid or hardness_grid(u)
    need = u.task_config.scene.min_hidden_objects
    gt = u.scene_ground_truth(grid)
    hidden = truth_hidden_cells(gt, u.task_config.shelf, grid, cfg, need if verdict_only else 0)
    n_hidden = hidden_object_count(gt, hidden)
    return SceneHardness(
        seed=int(seed),
        hidden_fraction=round(hidden_share(gt.semantics, hidden), 4),
        hidden_objects=n_hidden,
        num_objects=len(u.shelf_scene.layouts[0]),
        hard=n_hidden >= need,
    )


def _load_cache(path: Path | None, settings: dict) -> dict[int, SceneHardness]:
    """Records of a previous scan made with the same settings; refuses other settings."""
    if path is None or not path.is_file():
        return {}
    data = json.loads(path.read_text())
    recorded = data.get("settings") or {}
    if isinstance(recorded.get("task"), dict):
        # A task recorded before fields were added reads with their defaults.
        task = config_from_dict(ShelfTaskConfig, recorded["task"], "settings.task.")
        recorded = {**recorded, "task": config_json(task)}
    if recorded != settings:
        raise ValueError(
            f"cache={path}: written with other settings ({data.get('settings')}); use another file"
        )
    return {int(k): SceneHardness(**v) for k, v in data["scenes"].items()}


def _task(task: ShelfTaskConfig | str | Path | None) -> ShelfTaskConfig:
    if isinstance(task, ShelfTaskConfig):
        return task.validate()
    return ShelfTaskConfig.from_yaml(task) if task else ShelfTaskConfig.default()


def hardness_records(
    seeds: Iterable[int],
    task: ShelfTaskConfig | str | Path | None = None,
    cache: Path | None = None,
) -> Iterator[SceneHardness]:
    """The record of each seed in order (`scene_hardness` with `verdict_only`): from `cache`
    (JSON) when there, else measured (one env for all) and written to `cache` at once, so an
    interrupted scan resumes. A cache made with other task settings is refused."""
    cfg = _task(task)
    settings = {"task": config_json(cfg), "grid": HARDNESS_GRID}
    cache = Path(cache) if cache else None
    known = _load_cache(cache, settings)
    if cache:
        cache.parent.mkdir(parents=True, exist_ok=True)
    env = None
    try:
        for seed in seeds:
            if seed not in known:
                env = env or make_shelf_env(obs_mode="none", task_config=cfg)
                known[seed] = scene_hardness(env, seed, verdict_only=True)
                if cache:
                    scenes = {str(k): asdict(v) for k, v in sorted(known.items())}
                    write_json_atomic(cache, {"settings": settings, "scenes": scenes})
            yield known[seed]
    finally:
        if env is not None:
            env.close()


def scan_hardness(
    split: str,
    n: int,
    task: ShelfTaskConfig | str | Path | None = None,
    cache: Path | None = None,
) -> list[SceneHardness]:
    """The records of the scenes of `split`, in seed order, up to the `n`-th hard one."""
    if n < 1:
        raise ValueError(f"n={n}: must be >= 1")
    cfg = _task(task)
    records: list[SceneHardness] = []
    with tqdm(total=n, desc=f"hard {split} scenes", unit="hard") as bar:
        for r in hardness_records(cfg.splits.range(split), cfg, cache):
            records.append(r)
            bar.update(int(r.hard))
            if sum(x.hard for x in records) == n:
                return records
    found = sum(x.hard for x in records)
    raise ValueError(f"n={n}: the {split} split has only {found} hard scenes")


def hard_seeds(
    split: str, n: int, task: ShelfTaskConfig | str | Path | None = None, cache: Path | None = None
) -> list[int]:
    """The first `n` seeds of `split` (in order) whose scenes pass the hardness filter."""
    return [r.seed for r in scan_hardness(split, n, task, cache) if r.hard]
