"""`mem eval-belief`: classical fusion vs the CNABU update on test scenes, K views each.

Every updater sees the same views (the data generator's deterministic mix of random actions
and fixed-set views for each seed) and the same evidence; reported are the means over scenes
of the metrics after K views and the milliseconds per update.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import torch
from tqdm import tqdm

from mem_maniskill.cnabu.inference import ClassicalUpdater, load_observation_updater
from mem_maniskill.cnabu.views import ViewSequence, observed_views
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.envs.shelf_env import make_shelf_env
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.metrics import map_metrics


def parse_seeds(text: str) -> list[int]:
    """'A-B' (inclusive) or 'A,B,C' -> seeds; raises ValueError naming the field."""
    try:
        if "-" in text:
            a, b = (int(v) for v in text.split("-", 1))
            if b < a:
                raise ValueError
            return list(range(a, b + 1))
        return [int(v) for v in text.split(",")]
    except ValueError as e:
        raise ValueError(f"seeds={text!r}: expected 'A-B' with A <= B, or 'A,B,C'") from e


@dataclass
class EvalBeliefConfig:
    """`mem eval-belief`: map quality and update time of belief updaters."""

    updater: tuple[str, ...] = ("classical", "cnabu")
    """Updaters to compare: classical and/or cnabu."""
    seeds: str = "200000-200019"
    """Test scenes, 'A-B' inclusive or 'A,B,C'."""
    views: int = 10
    weights: Path | None = None
    """CNABU checkpoint (default: the shipped assets/weights/cnabu_obs.pt)."""
    camera_width: int = 320
    camera_height: int = 240
    json: bool = False
    device: str = "cpu"


def eval_belief(cfg: EvalBeliefConfig) -> dict:
    """Run the comparison: {updater: {occ_miou, sem_miou, occ_ece, sem_ece, ms_per_update}}."""
    unknown = set(cfg.updater) - {"classical", "cnabu"}
    if unknown:
        raise ValueError(f"updater={sorted(unknown)}: allowed 'classical', 'cnabu'")
    if cfg.views < 1:
        raise ValueError(f"views={cfg.views}: must be >= 1")
    seeds = parse_seeds(cfg.seeds)
    cnabu = load_observation_updater(cfg.weights, cfg.device) if "cnabu" in cfg.updater else None
    env = make_shelf_env(camera_width=cfg.camera_width, camera_height=cfg.camera_height)
    u = env.unwrapped
    grid = cnabu.grid if cnabu else None
    seq = ViewSequence(views=cfg.views, max_tries=max(60, 5 * cfg.views))
    sums: dict[str, dict[str, float]] = {name: {} for name in cfg.updater}
    for seed in tqdm(seeds, desc="eval-belief", unit="scene"):
        env.reset(seed=seed)
        if grid is None:
            grid = GridSpec.preset("coarse", u.task_config.shelf.interior_min)
        updaters = {"classical": ClassicalUpdater(grid), "cnabu": cnabu}
        beliefs = {n: Belief.prior(grid, NUM_CLASSES, device=cfg.device) for n in cfg.updater}
        times = {n: 0.0 for n in cfg.updater}
        gt = u.scene_ground_truth(grid)
        done = 0
        for _, ev in observed_views(u, seed, seq, grid, cfg.device):
            for n in cfg.updater:
                t0 = time.perf_counter()
                beliefs[n] = updaters[n].update(beliefs[n], ev)
                if cfg.device.startswith("cuda"):
                    torch.cuda.synchronize()
                times[n] += time.perf_counter() - t0
            done += 1
        for n in cfg.updater:
            m = map_metrics(beliefs[n].to("cpu"), gt)
            m["ms_per_update"] = 1000 * times[n] / max(done, 1)
            for k, v in m.items():
                sums[n][k] = sums[n].get(k, 0.0) + v / len(seeds)
    env.close()
    return {
        "seeds": cfg.seeds,
        "views": cfg.views,
        "grid": list(grid.shape),
        **{n: {k: round(v, 4) for k, v in s.items()} for n, s in sums.items()},
    }
