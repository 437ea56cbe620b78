"""`mem eval-push-model`: post-push beliefs against the exact post-push ground truth.

The rows: the unchanged pre-push belief ("nothing moved", `prior`), the rigid push prediction
(`mapping.push_prior.rigid_push`, objects in the tool's path move with it), the push model's
prediction as it is (`push_model`), the same gated (`gated`: the pre-push belief wherever
the push can change nothing, `mapping.post_push.gated_belief`), the push simulated on the
map's own objects (`rollout`, `envs.rollout`: what an ensemble of rollouts agrees on
carried, what it disputes forgotten; no scene state read) and, on the live scenes
only, two privileged rows, analysis bounds: `oracle` (each object's cells moved by its true
motion) and `oracle_motions` (the rollout's objects, the map's boxes, each carried by the true
motion of the object it stands for: what the rollout would give with exact physics, so
`oracle_motions` - `rollout` is what its motions lose and `oracle` - `oracle_motions` what its
objects lose).

Two sources of pushes. Live (default): for each test scene, build the belief from a few views
(observation CNABU, or classical fusion when its weights are missing), then execute random
feasible pushes physically, each from the state the previous one left; every row carries its
own belief across them. From a push dataset (`--data`, made by `mem generate --pushes K
[--post-views M]`): each scene's stored views make the pre-push belief, each of its pushes
(all from that state) is scored, and with post-push views each row is scored again after the
observation CNABU has taken them (`<row>+views`): whether the views can repair what the
post-push belief got wrong. No simulator runs then.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tqdm import tqdm

from mem_maniskill.cnabu.data import PushRecord, SceneDataset
from mem_maniskill.cnabu.inference import (
    ClassicalUpdater,
    CNABUUpdater,
    PushPredictor,
    load_observation_updater,
    load_push_predictor,
)
from mem_maniskill.cnabu.views import ViewSequence, observed_views
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.envs.config import ShelfTaskConfig
from mem_maniskill.envs.privileged import (
    PrivilegedPushConfig,
    map_object_motions,
    privileged_push,
    scene_parts,
)
from mem_maniskill.envs.rollout import PushRollout, map_boxes, rollout_post_push_belief
from mem_maniskill.eval.belief_eval import parse_seeds
from mem_maniskill.geometry.push import PushConfig
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import GroundTruth, Primitives
from mem_maniskill.mapping.metrics import map_metrics
from mem_maniskill.mapping.post_push import PostPushGate, object_motions, true_motion_belief
from mem_maniskill.mapping.push_prior import rigid_push
from mem_maniskill.mapping.swept import SweptVolume

ROWS = ("prior", "rigid", "push_model", "gated", "rollout")
"""The rows of every evaluation."""
PRIVILEGED_ROWS = ("oracle", "oracle_motions")
"""The rows live runs add: analysis bounds that read the objects' true motions."""


@dataclass
class EvalPushConfig:
    """`mem eval-push-model`: post-push map quality of the push model vs no-learning rows."""

    seeds: str = "200000-200019"
    """Live: test scenes, 'A-B' inclusive or 'A,B,C'."""
    pushes: int = 1
    """Live: pushes per scene (each from the state the previous one left)."""
    views: int = 6
    """Live: views before the first push."""
    task: Path | None = None
    """Live: task spec YAML (default: tasks/shelf.yaml), e.g. tasks/shelf_sparse.yaml to ask
    how the rows fare where a push has room and touches fewer objects."""
    data: Path | None = None
    """A push dataset (`mem generate --pushes K`) instead of live scenes: its views make the
    pre-push beliefs, its pushes are scored (`seeds`, `pushes`, `views` unused)."""
    weights: Path | None = None
    """Push CNABU checkpoint (default: the shipped assets/weights/cnabu_push.pt)."""
    obs_weights: Path | None = None
    """Observation CNABU for the pre-push belief (default: shipped; classical if missing)."""
    gate: PostPushGate = field(default_factory=PostPushGate)
    """The `gated` row's settings."""
    rollout: PushRollout = field(default_factory=PushRollout)
    """The `rollout` row's settings (the push simulated on the map's objects)."""
    camera_width: int = 320
    camera_height: int = 240
    push_tries: int = 30
    match_reach: float = 0.08
    """Live, `oracle_motions`: a map box stands for the nearest object of its label whose
    base centre is within this of its centre (m)."""
    json: bool = False
    device: str = "cpu"

    def validate(self) -> None:
        if self.data is None and (self.pushes < 1 or self.views < 1):
            raise ValueError(f"pushes={self.pushes}, views={self.views}: both must be >= 1")
        if self.match_reach <= 0:
            raise ValueError(f"match_reach={self.match_reach}: must be > 0 m")
        if self.data is not None and self.task is not None:
            raise ValueError(f"task={self.task}: live scenes only; a dataset has its own scenes")
        if self.data is not None and not Path(self.data).is_dir():
            raise ValueError(f"data={self.data}: not a dataset folder")
        self.gate.validate("gate.")
        self.rollout.validate("rollout.")


class _Scores:
    """Sums of `map_metrics` per row, and the mean of each."""

    def __init__(self) -> None:
        self.sums: dict[str, dict[str, float]] = {}
        self.counts: dict[str, int] = {}

    def add(self, row: str, belief: Belief, gt: GroundTruth) -> None:
        s = self.sums.setdefault(row, {})
        for k, v in map_metrics(belief.to("cpu"), gt).items():
            s[k] = s.get(k, 0.0) + v
        self.counts[row] = self.counts.get(row, 0) + 1

    def means(self) -> dict[str, dict[str, float]]:
        return {
            r: {k: round(v / self.counts[r], 4) for k, v in s.items()} for r, s in self.sums.items()
        }


@dataclass
class _Models:
    updater: ClassicalUpdater | CNABUUpdater
    plain: PushPredictor
    gated: PushPredictor
    rollout: PushRollout
    task: ShelfTaskConfig = field(default_factory=ShelfTaskConfig)
    push: PushConfig = field(default_factory=PushConfig)
    ms: float = 0.0
    """Milliseconds spent in the plain push model's predictions."""

    def post_push(self, beliefs: dict[str, Belief], swept: SweptVolume) -> dict[str, Belief]:
        """Each row's belief after the push, from that row's belief before it."""
        t0 = time.perf_counter()
        model = self.plain.predict(beliefs["push_model"], swept)[0]
        self.ms += 1000 * (time.perf_counter() - t0)
        return {
            "prior": beliefs["prior"],
            "rigid": rigid_push(beliefs["rigid"], swept, self.plain.grid),
            "push_model": model,
            "gated": self.gated.predict(beliefs["gated"], swept)[0],
            "rollout": rollout_post_push_belief(
                beliefs["rollout"], self.plain.grid, swept, self.task, self.push, self.rollout
            ),
        }


def _models(cfg: EvalPushConfig) -> _Models:
    plain = load_push_predictor(cfg.weights, cfg.device)
    gated = PushPredictor(plain.model, plain.grid, cfg.device, gate=cfg.gate)
    try:
        updater = load_observation_updater(cfg.obs_weights, cfg.device)
    except FileNotFoundError:
        if cfg.obs_weights is not None:
            raise
        updater = ClassicalUpdater(plain.grid)
    if updater.grid != plain.grid:
        raise ValueError(f"obs_weights grid {updater.grid} != push model grid {plain.grid}")
    return _Models(updater, plain, gated, cfg.rollout)


def eval_push_model(cfg: EvalPushConfig) -> dict:
    """Returns {rows: names in order, <row>: mean metrics; pushes, collisions,
    ms_per_prediction (the push model's)}."""
    cfg.validate()
    models = _models(cfg)
    scores = _Scores()
    if cfg.data is None:
        count, collisions = _live(cfg, models, scores)
        source = {"seeds": cfg.seeds}
    else:
        count, collisions = _from_dataset(Path(cfg.data), models, scores)
        source = {"data": str(cfg.data)}
    if count == 0:
        raise RuntimeError("no feasible push in any scene")
    means = scores.means()
    return {
        **source,
        "pushes": count,
        "collisions": collisions,
        "ms_per_prediction": round(models.ms / count, 2),
        "rows": list(means),
        **means,
    }


def _live(cfg: EvalPushConfig, models: _Models, scores: _Scores) -> tuple[int, int]:
    from mem_maniskill.envs.shelf_env import make_shelf_env

    grid = models.plain.grid
    env = make_shelf_env(
        camera_width=cfg.camera_width, camera_height=cfg.camera_height, task_config=cfg.task
    )
    u = env.unwrapped
    models.task, models.push = u.task_config, u.push_config
    seq = ViewSequence(views=cfg.views, max_tries=max(60, 5 * cfg.views))
    count, collisions = 0, 0
    for seed in tqdm(parse_seeds(cfg.seeds), desc="eval-push-model", unit="scene"):
        env.reset(seed=seed)
        belief = Belief.prior(grid, NUM_CLASSES, device=cfg.device)
        for _, ev in observed_views(u, seed, seq, grid, cfg.device):
            belief = models.updater.update(belief, ev)
        beliefs = {row: belief for row in (*ROWS, *PRIVILEGED_ROWS)}
        rng = PrivilegedPushConfig().rng(seed)
        for _ in range(cfg.pushes):
            parts = scene_parts(u)
            res = privileged_push(u, rng, cfg.push_tries)
            if res is None:
                break
            gt = u.scene_ground_truth(grid)
            beliefs = {
                **models.post_push(beliefs, res.swept),
                **_privileged_rows(u, beliefs, grid, parts, cfg),
            }
            for row, b in beliefs.items():
                scores.add(row, b, gt)
            count += 1
            collisions += res.collision
    env.close()
    return count, collisions


def _privileged_rows(
    u, beliefs: dict[str, Belief], grid: GridSpec, parts: Primitives, cfg: EvalPushConfig
) -> dict[str, Belief]:
    """The privileged rows after the push just executed (`parts`: the scene before it),
    from one reading of the objects' true motions (`oracle_post_push_belief`'s)."""
    truth = object_motions(parts, scene_parts(u))
    boxes = map_boxes(beliefs["oracle_motions"], grid, cfg.rollout)
    motions = map_object_motions(boxes, parts, truth, cfg.match_reach)
    return {
        "oracle": true_motion_belief(beliefs["oracle"], grid, parts, truth),
        "oracle_motions": true_motion_belief(beliefs["oracle_motions"], grid, boxes, motions),
    }


def _from_dataset(root: Path, models: _Models, scores: _Scores) -> tuple[int, int]:
    data = SceneDataset(root)
    if data.grid != models.plain.grid:
        raise ValueError(f"data={root}: grid {data.grid} != push model grid {models.plain.grid}")
    count, collisions = 0, 0
    for r in tqdm(data, desc="eval-push-model", unit="scene"):
        belief = Belief.prior(data.grid, data.num_classes)
        for k in range(r.num_views):
            belief = models.updater.update(belief, r.evidence(k))
        for push in r.pushes:
            gt = GroundTruth(
                torch.from_numpy(push.gt_occupancy_after),
                torch.from_numpy(push.gt_semantics_after.astype("int64")),
                None,
            )
            after = models.post_push({row: belief for row in ROWS}, push.swept)
            for row, b in after.items():
                scores.add(row, b, gt)
                if push.num_views_after:
                    scores.add(f"{row}+views", _views_after(models.updater, b, push), gt)
            count += 1
            collisions += push.collision
    return count, collisions


def _views_after(updater, belief: Belief, push: PushRecord) -> Belief:
    """The belief after the push's recorded post-push views."""
    for k in range(push.num_views_after):
        belief = updater.update(belief, push.views_after.evidence(k))
    return belief
