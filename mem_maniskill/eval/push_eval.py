"""`mem eval-push-model`: the manipulation CNABU against two no-learning predictions.

For each test scene: build the belief from a few views (observation CNABU, or classical
fusion when its weights are missing), then execute random feasible pushes physically; after
each, compare with the exact post-push ground truth the push model's predicted belief, the
rigid push prediction (`mapping.push_prior.rigid_push`, objects in the tool's path move with
it) and the unchanged pre-push belief ("nothing moved", `prior`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from mem_maniskill.cnabu.inference import (
    ClassicalUpdater,
    load_observation_updater,
    load_push_predictor,
)
from mem_maniskill.cnabu.views import ViewSequence, observed_views
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.envs.privileged import PrivilegedPushConfig, privileged_push
from mem_maniskill.envs.shelf_env import make_shelf_env
from mem_maniskill.eval.belief_eval import parse_seeds
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.metrics import map_metrics
from mem_maniskill.mapping.push_prior import rigid_push


@dataclass
class EvalPushConfig:
    """`mem eval-push-model`: post-push map quality of the push model vs the prior."""

    seeds: str = "200000-200019"
    """Test scenes, 'A-B' inclusive or 'A,B,C'."""
    pushes: int = 1
    """Pushes per scene (each from the state the previous one left)."""
    views: int = 6
    """Views before the first push."""
    weights: Path | None = None
    """Push CNABU checkpoint (default: the shipped assets/weights/cnabu_push.pt)."""
    obs_weights: Path | None = None
    """Observation CNABU for the pre-push belief (default: shipped; classical if missing)."""
    camera_width: int = 320
    camera_height: int = 240
    push_tries: int = 30
    json: bool = False
    device: str = "cpu"


def eval_push_model(cfg: EvalPushConfig) -> dict:
    """Returns {push_model, rigid, prior: metrics; pushes, collisions, ms_per_prediction}."""
    if cfg.pushes < 1 or cfg.views < 1:
        raise ValueError(f"pushes={cfg.pushes}, views={cfg.views}: both must be >= 1")
    predictor = load_push_predictor(cfg.weights, cfg.device)
    grid = predictor.grid
    try:
        updater = load_observation_updater(cfg.obs_weights, cfg.device)
    except FileNotFoundError:
        if cfg.obs_weights is not None:
            raise
        updater = ClassicalUpdater(grid)
    env = make_shelf_env(camera_width=cfg.camera_width, camera_height=cfg.camera_height)
    u = env.unwrapped
    seq = ViewSequence(views=cfg.views, max_tries=max(60, 5 * cfg.views))
    sums = {"push_model": {}, "rigid": {}, "prior": {}}
    count, collisions, ms = 0, 0, 0.0
    for seed in tqdm(parse_seeds(cfg.seeds), desc="eval-push-model", unit="scene"):
        env.reset(seed=seed)
        belief = Belief.prior(grid, NUM_CLASSES, device=cfg.device)
        for _, ev in observed_views(u, seed, seq, grid, cfg.device):
            belief = updater.update(belief, ev)
        prior, predicted, rigid = belief, belief, belief
        rng = PrivilegedPushConfig().rng(seed)
        for _ in range(cfg.pushes):
            res = privileged_push(u, rng, cfg.push_tries)
            if res is None:
                break
            gt = u.scene_ground_truth(grid)
            t0 = time.perf_counter()
            predicted, _ = predictor.predict(predicted, res.swept)
            ms += 1000 * (time.perf_counter() - t0)
            rigid = rigid_push(rigid, res.swept, grid)
            for name, b in (("push_model", predicted), ("rigid", rigid), ("prior", prior)):
                for k, v in map_metrics(b.to("cpu"), gt).items():
                    sums[name][k] = sums[name].get(k, 0.0) + v
            count += 1
            collisions += res.collision
    env.close()
    if count == 0:
        raise RuntimeError("no feasible push in any scene")
    return {
        "seeds": cfg.seeds,
        "pushes": count,
        "collisions": collisions,
        "ms_per_prediction": round(ms / count, 2),
        **{n: {k: round(v / count, 4) for k, v in s.items()} for n, s in sums.items()},
    }
