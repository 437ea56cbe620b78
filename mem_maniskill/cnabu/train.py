"""`mem train-cnabu`: train a CNABU network on generated data, with validation every epoch,
TensorBoard logs, atomic checkpoints (config and grid embedded), resume and early stopping.
OUT/weights.pt is the best checkpoint without optimizer state, the file that ships.

The observation model is trained as it is used: applied recursively over each scene's view
sequence starting from the prior, with the loss after every update (gradients are cut
between updates to keep CPU training affordable). The push model learns, from the belief
after a scene's views and a push from that state, the belief after the push and which cells
it changed; every push of a scene is a sample (the pre-push belief is built once per scene).
"""

from __future__ import annotations

import json
import math
import random
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import torch
import torch.nn.functional as F
from tqdm import tqdm

from mem_maniskill.cnabu.checkpoint import (
    check_checkpoint,
    load_checkpoint,
    save_checkpoint,
    slim_checkpoint,
)
from mem_maniskill.cnabu.data import PushRecord, SceneDataset, SceneRecord
from mem_maniskill.cnabu.inference import (
    ClassicalUpdater,
    load_observation_updater,
    load_push_predictor,
)
from mem_maniskill.cnabu.losses import beta_loss, dirichlet_loss
from mem_maniskill.cnabu.networks import NetConfig, ObservationCNABU, PushCNABU, push_maps
from mem_maniskill.fileio import output_lock, write_json_atomic
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import Evidence, update
from mem_maniskill.mapping.ground_truth import GroundTruth
from mem_maniskill.mapping.metrics import map_metrics
from mem_maniskill.mapping.push_prior import rigid_push


@dataclass
class TrainConfig:
    """`mem train-cnabu`: one model trained on a `mem generate` dataset."""

    model: Literal["obs", "push"] = "obs"
    """obs: the observation update; push: the manipulation update (needs data with pushes)."""
    data: Path = Path("data/cnabu/train")
    val: Path = Path("data/cnabu/val")
    out: Path = Path("runs/cnabu_obs")
    epochs: int = 15
    batch_size: int = 4
    lr: float = 1e-3
    width: int = 32
    sequence: int = 6
    """obs: views per training sequence: a random contiguous run of each scene's views, or,
    when longer than a scene's views, random orders of all of them one after another (views
    revisited), which trains the recursion for episodes longer than the stored sequences."""
    init: Path | None = None
    """Start from these weights (fine-tuning), e.g. assets/weights/cnabu_obs.pt; ignored when
    resuming from OUT/last.pt."""
    obs_weights: Path | None = None
    """push: observation CNABU that builds the pre-push beliefs (default: classical fusion)."""
    push_weights: Path | None = None
    """obs, on data with views after its pushes (`mem generate --post-views`): the manipulation
    CNABU (frozen) that carries a sequence across its push, as in the mapping loop (default:
    the shipped weights)."""
    post_push_forget: float | None = None
    """obs, push sequences: columns whose P(changed) exceeds this go back to the prior after
    the push, as the loop's `post_push_forget` does (None: the prediction as it is)."""
    push_sequences: float = 0.5
    """obs: share of training batches of such data that run views, a push and views of the
    scene after it (the rest: view sequences of the scene before the push)."""
    kl_weight: float = 0.2
    anneal_epochs: int = 5
    """The KL term ramps from 0 to kl_weight over these epochs (0: full weight from the start,
    e.g. when fine-tuning with `init`)."""
    occupied_weight: float = 3.0
    """Weight of occupied voxels in the occupancy loss (they are ~15 % of the grid)."""
    object_weight: float = 3.0
    """Weight of object cells (vs background, ~60 % of the map) in the semantic loss."""
    changed_weight: float = 3.0
    """push: weight of changed cells in the P(changed) loss."""
    push_base: Literal["rigid", "prior"] = "rigid"
    """push: "rigid" learns a correction of the rigid push prediction (`mapping.push_prior`);
    "prior" predicts freely and blends with the pre-push belief (the first shipped model)."""
    select: Literal["val_loss", "sem_miou", "gain"] = "val_loss"
    """What makes a checkpoint the best one (and what early stopping waits for): the lowest
    validation loss, the highest validation semantic mIoU of the model (push: after the
    push), or (push) "gain": the highest of the lesser of its occupancy and semantic mIoU
    gains over the better of the rigid prediction and the "nothing moved" prior. The
    evidential loss keeps falling while the push model's semantic mIoU peaks early."""
    patience: int = 4
    """Stop after this many epochs without a better `select` value."""
    resume: bool = False
    """Continue from OUT/last.pt."""
    seed: int = 0
    threads: int = 2
    device: str = "cpu"

    def validate(self) -> None:
        for name in ("epochs", "batch_size", "width", "sequence", "patience", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)}: must be >= 1")
        if self.anneal_epochs < 0:
            raise ValueError(f"anneal_epochs={self.anneal_epochs}: must be >= 0")
        if self.width % 8:
            raise ValueError(f"width={self.width}: must be a multiple of 8")
        if self.post_push_forget is not None and not 0.0 < self.post_push_forget < 1.0:
            raise ValueError(f"post_push_forget={self.post_push_forget}: allowed (0, 1) or None")
        if not 0.0 <= self.push_sequences <= 1.0:
            raise ValueError(f"push_sequences={self.push_sequences}: allowed 0..1")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"lr={self.lr}: must be a positive number")
        if self.model not in ("obs", "push"):
            raise ValueError(f"model={self.model!r}: allowed 'obs', 'push'")
        if self.select not in ("val_loss", "sem_miou", "gain"):
            raise ValueError(f"select={self.select!r}: allowed 'val_loss', 'sem_miou', 'gain'")
        if self.select == "gain" and self.model != "push":
            raise ValueError("select='gain': only for model='push' (gains over its baselines)")
        if self.push_base not in ("rigid", "prior"):
            raise ValueError(f"push_base={self.push_base!r}: allowed 'rigid', 'prior'")


def _evidence(records: list[SceneRecord], index: list[int], device: str = "cpu") -> Evidence:
    """Evidence of view index[i] of records[i], batched."""
    return _batch([r.evidence(k) for r, k in zip(records, index)], device)


def _batch(ev: list[Evidence], device: str = "cpu") -> Evidence:
    """Evidences of batch 1 as one batch."""
    return Evidence(
        *(
            torch.cat([getattr(e, f) for e in ev]).to(device)
            for f in ("occupied", "free", "semantic")
        )
    )


def _stack(arrays, device: str, dtype=None) -> torch.Tensor:
    t = torch.stack([torch.from_numpy(a) for a in arrays]).to(device)
    return t if dtype is None else t.to(dtype)


def _gt(occupancy, semantics) -> GroundTruth:
    return GroundTruth(
        torch.from_numpy(occupancy), torch.from_numpy(semantics.astype("int64")), None
    )


def _map_loss(
    b: Belief, occ: torch.Tensor, sem: torch.Tensor, kl: float, cfg: TrainConfig
) -> torch.Tensor:
    weight = torch.full((b.num_classes,), cfg.object_weight)
    weight[0] = 1.0
    occ_loss = beta_loss(b.alpha, b.beta, occ, kl, cfg.occupied_weight)
    return occ_loss + dirichlet_loss(b.lam, sem, kl, class_weight=weight)


def view_order(rng: random.Random, num_views: int, length: int) -> list[int]:
    """`length` view indices of a scene with `num_views` views: a random contiguous run when
    there are enough, else random permutations of all views, one after another."""
    if num_views < 1 or length < 1:
        raise ValueError(f"num_views={num_views}, length={length}: both must be >= 1")
    if length <= num_views:
        start = rng.randint(0, num_views - length)
        return list(range(start, start + length))
    order: list[int] = []
    while len(order) < length:
        perm = list(range(num_views))
        rng.shuffle(perm)
        order += perm
    return order[:length]


@dataclass
class SequencePlan:
    """The views a training batch runs: per scene, indices of its views before the push and,
    for a push sequence, the push and indices of the views after it."""

    before: list[list[int]]
    pushes: list[int] | None = None
    after: list[list[int]] | None = None

    @property
    def length(self) -> int:
        return len(self.before[0]) + (len(self.after[0]) if self.after else 0)

    def views(self, recs: list[SceneRecord], before: bool, device: str) -> list[Evidence]:
        """The batch's evidence, update by update, of the views before or after the push."""
        if before:
            return [
                _evidence(recs, [o[k] for o in self.before], device)
                for k in range(len(self.before[0]))
            ]
        views = [r.pushes[i].views_after for r, i in zip(recs, self.pushes)]
        return [
            _batch([v.evidence(o[k]) for v, o in zip(views, self.after)], device)
            for k in range(len(self.after[0]))
        ]


def _targets(recs: list[SceneRecord], pushes: list[int] | None, device: str):
    """Ground-truth occupancy and semantics of the batch, before or after the given pushes."""
    if pushes is None:
        occ, sem = [r.gt_occupancy for r in recs], [r.gt_semantics for r in recs]
    else:
        chosen = [r.pushes[i] for r, i in zip(recs, pushes)]
        occ = [p.gt_occupancy_after for p in chosen]
        sem = [p.gt_semantics_after for p in chosen]
    return _stack(occ, device), _stack(sem, device, torch.long)


class ObsTask:
    """Recursive training of the observation CNABU over view sequences."""

    kind = "obs"
    model_key = "cnabu"

    def __init__(self, cfg: TrainConfig, train_set: SceneDataset, val_set: SceneDataset):
        self.cfg, self.train_set, self.val_set, self.grid = cfg, train_set, val_set, train_set.grid
        net = NetConfig(
            height_bins=self.grid.shape[2], num_classes=train_set.num_classes, width=cfg.width
        )
        self.model = ObservationCNABU(net).to(cfg.device)
        self.predictor = None
        if any(r.pushes_seen_after for r in (*train_set.records, *val_set.records)):
            self.predictor = load_push_predictor(cfg.push_weights, cfg.device)
            if self.predictor.grid != self.grid:
                raise ValueError(
                    f"push_weights grid {self.predictor.grid} != data grid {self.grid}"
                )

    def batches(self, rng: random.Random) -> list[list[SceneRecord]]:
        order = list(self.train_set.records)
        rng.shuffle(order)
        return [
            order[i : i + self.cfg.batch_size] for i in range(0, len(order), self.cfg.batch_size)
        ]

    def loss(
        self, recs: list[SceneRecord], kl: float, rng: random.Random | None = None, opt=None
    ) -> float:
        """Mean loss over a recursive run; when training (rng given) random sequences of
        `sequence` updates, else every view once in order. A batch of scenes with views after
        their pushes runs, with probability `push_sequences` when training and always when
        validating, views, a push (the frozen manipulation CNABU) and views after it."""
        plan = self._plan(recs, rng)
        cfg = self.cfg
        before = _targets(recs, None, cfg.device)
        belief = Belief.prior(self.grid, self.model.cfg.num_classes, len(recs), cfg.device)
        belief, total = self._run(belief, plan.views(recs, True, cfg.device), before, kl, opt)
        if plan.pushes is None:
            return total / plan.length
        belief = self._push(belief, [r.pushes[i] for r, i in zip(recs, plan.pushes)])
        after = _targets(recs, plan.pushes, cfg.device)
        belief, more = self._run(belief, plan.views(recs, False, cfg.device), after, kl, opt)
        return (total + more) / plan.length

    def _plan(self, recs: list[SceneRecord], rng: random.Random | None) -> SequencePlan:
        """Which views (and which push) a batch runs."""
        pushed = self.predictor is not None and all(r.pushes_seen_after for r in recs)
        if rng is None:
            pre = [list(range(min(r.num_views for r in recs)))] * len(recs)
            if not pushed:
                return SequencePlan(pre)
            first = [r.pushes_seen_after[0] for r in recs]
            n_after = min(r.pushes[i].num_views_after for r, i in zip(recs, first))
            return SequencePlan(pre, first, [list(range(n_after))] * len(recs))
        length = self.cfg.sequence
        if not pushed or length < 2 or rng.random() >= self.cfg.push_sequences:
            return SequencePlan([view_order(rng, r.num_views, length) for r in recs])
        n_pre = rng.randint(1, min(min(r.num_views for r in recs), length - 1))
        chosen = [rng.choice(r.pushes_seen_after) for r in recs]
        pre = [view_order(rng, r.num_views, n_pre) for r in recs]
        post = [
            view_order(rng, r.pushes[i].num_views_after, length - n_pre)
            for r, i in zip(recs, chosen)
        ]
        return SequencePlan(pre, chosen, post)

    def _run(self, belief: Belief, evidence: list[Evidence], target, kl: float, opt):
        """Recursive updates over `evidence`, the loss after each against `target`."""
        total = 0.0
        for ev in evidence:
            pred = self.model(belief, ev)
            loss = _map_loss(pred, *target, kl, self.cfg)
            if opt is not None:
                _step(opt, loss, self.model)
            total += float(loss.detach())
            belief = Belief(pred.alpha.detach(), pred.beta.detach(), pred.lam.detach())
        return belief, total

    def _push(self, belief: Belief, pushes: list[PushRecord]) -> Belief:
        """Each scene's belief carried across its push by the manipulation CNABU (and with
        `post_push_forget` its changed columns forgotten)."""
        out = []
        for i, p in enumerate(pushes):
            predicted, p_changed = self.predictor.predict(belief.element(i), p.swept)
            if self.cfg.post_push_forget is not None:
                predicted = predicted.with_columns_forgotten(p_changed > self.cfg.post_push_forget)
            out.append(predicted)
        return Belief.cat(out).to(self.cfg.device)

    def val_batches(self) -> list[list[SceneRecord]]:
        recs, n = self.val_set.records, self.cfg.batch_size
        return [recs[i : i + n] for i in range(0, len(recs), n)]

    @torch.no_grad()
    def metrics(self) -> dict:
        """Mean metrics after 10 recursive updates, for the model and for classical fusion;
        on longer validation sequences (the planners' episodes) also the model's after all
        their views (`cnabu_all/*`), where a drift over an episode shows."""
        sums: dict[str, float] = {}
        dev = self.cfg.device
        pushed = sum(bool(r.pushes_seen_after) for r in self.val_set)
        longer = sum(r.num_views > 10 for r in self.val_set)
        for r in self.val_set:
            learned = Belief.prior(self.grid, self.val_set.num_classes, 1, dev)
            classical = learned.clone()
            for i in range(min(10, r.num_views)):
                ev = _evidence([r], [i], dev)
                learned = self.model(learned, ev)
                classical = update(classical, ev)
            gt = _gt(r.gt_occupancy, r.gt_semantics)
            _add_metrics(sums, "cnabu", learned, gt, len(self.val_set))
            _add_metrics(sums, "classical", classical, gt, len(self.val_set))
            if r.num_views > 10:
                end = learned
                for i in range(10, r.num_views):
                    end = self.model(end, _evidence([r], [i], dev))
                _add_metrics(sums, "cnabu_all", end, gt, longer)
            if self.predictor is not None and r.pushes_seen_after:
                self._after_push_metrics(r, learned, sums, pushed)
        return sums

    def _after_push_metrics(self, r: SceneRecord, belief: Belief, sums: dict, n: int) -> None:
        """Metrics (averaged over the `n` scenes with views after a push) of the belief carried
        across the scene's first such push, right after it and after those views."""
        push = r.pushes[r.pushes_seen_after[0]]
        gt = _gt(push.gt_occupancy_after, push.gt_semantics_after)
        belief = self._push(belief, [push])
        stages = [("after_push", belief)]
        for k in range(push.num_views_after):
            belief = self.model(belief, _batch([push.views_after.evidence(k)], self.cfg.device))
        stages.append(("after_push_views", belief))
        for name, b in stages:
            _add_metrics(sums, name, b, gt, n)


@dataclass
class PushSample:
    belief: Belief
    maps: torch.Tensor
    occ_after: torch.Tensor
    sem_after: torch.Tensor
    changed: torch.Tensor
    rigid: Belief
    """`rigid_push` of the belief: the no-learning prediction (and base "rigid"'s input)."""


class PushTask:
    """Training of the manipulation CNABU on (belief after the views, push) -> scene after."""

    kind = "push"
    model_key = "push_model"

    def __init__(self, cfg: TrainConfig, train_set: SceneDataset, val_set: SceneDataset):
        self.cfg, self.grid = cfg, train_set.grid
        updater = (
            load_observation_updater(cfg.obs_weights)
            if cfg.obs_weights
            else ClassicalUpdater(self.grid)
        )
        if updater.grid != self.grid:
            raise ValueError(f"obs_weights grid {updater.grid} != data grid {self.grid}")
        self.train_samples = self._samples(train_set, updater)
        self.val_samples = self._samples(val_set, updater)
        if not self.train_samples or not self.val_samples:
            raise ValueError("push training needs datasets generated with --pushes K (K >= 1)")
        net = NetConfig(
            height_bins=self.grid.shape[2],
            num_classes=train_set.num_classes,
            width=cfg.width,
            base=cfg.push_base,
        )
        self.model = PushCNABU(net).to(cfg.device)

    def _samples(self, data: SceneDataset, updater) -> list[PushSample]:
        out = []
        for r in tqdm(data, desc="pre-push beliefs", unit="scene", leave=False):
            if not r.pushes:
                continue
            belief = Belief.prior(self.grid, data.num_classes)
            for k in range(r.num_views):
                belief = updater.update(belief, r.evidence(k)).to("cpu")
            occ_before = torch.from_numpy(r.gt_occupancy)
            sem_before = torch.from_numpy(r.gt_semantics.astype("int64"))
            for p in r.pushes:
                occ_after = torch.from_numpy(p.gt_occupancy_after)
                sem_after = torch.from_numpy(p.gt_semantics_after.astype("int64"))
                changed = (occ_after != occ_before).any(dim=-1) | (sem_after != sem_before)
                rigid = rigid_push(belief, p.swept, self.grid)
                maps = push_maps(p.swept, self.grid)
                out.append(PushSample(belief, maps, occ_after, sem_after, changed, rigid))
        return out

    def batches(self, rng: random.Random) -> list[list[PushSample]]:
        order = list(self.train_samples)
        rng.shuffle(order)
        return [
            order[i : i + self.cfg.batch_size] for i in range(0, len(order), self.cfg.batch_size)
        ]

    def _forward(self, batch: list[PushSample]):
        dev = self.cfg.device

        def cat(beliefs: list[Belief]) -> Belief:
            return Belief(
                *(
                    torch.cat([getattr(b, f) for b in beliefs]).to(dev)
                    for f in ("alpha", "beta", "lam")
                )
            )

        maps = torch.stack([s.maps for s in batch]).to(dev)
        rigid = cat([s.rigid for s in batch]) if self.model.cfg.base == "rigid" else None
        return self.model(cat([s.belief for s in batch]), maps, rigid)

    def loss(self, batch: list[PushSample], kl: float, rng=None, opt=None) -> float:
        dev = self.cfg.device
        pred, p_changed = self._forward(batch)
        occ = torch.stack([s.occ_after for s in batch]).to(dev)
        sem = torch.stack([s.sem_after for s in batch]).to(dev)
        changed = torch.stack([s.changed for s in batch]).to(dev).float()
        weight = 1 + (self.cfg.changed_weight - 1) * changed
        bce = F.binary_cross_entropy(p_changed.clamp(1e-6, 1 - 1e-6), changed, weight=weight)
        loss = _map_loss(pred, occ, sem, kl, self.cfg) + bce
        if opt is not None:
            _step(opt, loss, self.model)
        return float(loss.detach())

    def val_batches(self) -> list[list[PushSample]]:
        s, n = self.val_samples, self.cfg.batch_size
        return [s[i : i + n] for i in range(0, len(s), n)]

    @torch.no_grad()
    def metrics(self) -> dict:
        """Post-push metrics of the push model, the rigid prediction and the 'nothing moved'
        prior."""
        sums: dict[str, float] = {}
        for s in self.val_samples:
            pred, _ = self._forward([s])
            gt = GroundTruth(s.occ_after, s.sem_after, None)
            for name, b in (
                ("push_model", pred.to("cpu")),
                ("rigid", s.rigid),
                ("prior", s.belief),
            ):
                for m, v in map_metrics(b, gt).items():
                    sums[f"{name}/{m}"] = sums.get(f"{name}/{m}", 0.0) + v / len(self.val_samples)
        return sums


def _add_metrics(sums: dict, name: str, belief: Belief, gt: GroundTruth, n: int) -> None:
    """Add `map_metrics` of `belief` / `n` to `sums` under `name/<metric>`."""
    for m, v in map_metrics(belief.to("cpu"), gt).items():
        sums[f"{name}/{m}"] = sums.get(f"{name}/{m}", 0.0) + v / n


def _selection_score(select: str, val_loss: float, metrics: dict, key: str) -> float:
    """What `TrainConfig.select` ranks an epoch by, lower better: the validation loss, or
    minus the semantic mIoU, or minus the lesser gain of occupancy and semantic mIoU over
    the better baseline (rigid prediction or prior)."""
    if select == "val_loss":
        return val_loss
    if select == "sem_miou":
        return -metrics[f"{key}/sem_miou"]
    return -min(
        metrics[f"{key}/{m}"] - max(metrics[f"rigid/{m}"], metrics[f"prior/{m}"])
        for m in ("occ_miou", "sem_miou")
    )


def _step(opt: torch.optim.Optimizer, loss: torch.Tensor, model: torch.nn.Module) -> None:
    opt.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
    opt.step()


RUN_FILES = ("last.pt", "best.pt", "weights.pt")
"""The checkpoints a run writes into OUT."""


def train(cfg: TrainConfig) -> dict:
    """Train; writes OUT/last.pt, OUT/best.pt, OUT/weights.pt, OUT/history.json and
    TensorBoard logs. OUT is locked for the run; an earlier run's checkpoints there are
    continued with `resume` and never written over without it."""
    cfg.validate()
    with output_lock(cfg.out) as out:
        resume = _resume_checkpoint(cfg, out)
        init = None
        if resume is None and cfg.init is not None:
            init = load_checkpoint(cfg.init, kind=cfg.model)
            if init["net"]["width"] != cfg.width:
                raise ValueError(
                    f"init {cfg.init}: width {init['net']['width']} != width={cfg.width}"
                )
        return _train(cfg, out, resume, init)


def _resume_checkpoint(cfg: TrainConfig, out: Path) -> dict | None:
    """OUT/last.pt when resuming; an earlier run's checkpoints in OUT without `resume` (or
    without last.pt to resume from) raise before any work starts."""
    found = [name for name in RUN_FILES if (out / name).exists()]
    if cfg.resume and (out / "last.pt").exists():
        return load_checkpoint(out / "last.pt", kind=cfg.model)
    if found:
        hint = "it has no last.pt to resume from" if cfg.resume else "pass --resume to continue it"
        raise ValueError(
            f"out={out}: holds an earlier run's checkpoints ({', '.join(found)}); {hint}, "
            "or choose a new --out"
        )
    return None


@dataclass
class _Run:
    """One training run: its task, optimizer and rng, and where it stands (the epochs' rows,
    the best selection score so far, the epochs without improvement)."""

    cfg: TrainConfig
    out: Path
    task: ObsTask | PushTask
    opt: torch.optim.Optimizer
    rng: random.Random
    history: list[dict] = field(default_factory=list)
    best: float = math.inf
    stale: int = 0

    @property
    def next_epoch(self) -> int:
        """The epoch to train next (0-based): one row per finished epoch."""
        return len(self.history)

    def start(self, resume: dict | None, init: dict | None, num_classes: int) -> None:
        """The state of model, optimizer and rng from a resume checkpoint, or initial weights."""
        model, grid = self.task.model, self.task.grid
        if resume is not None:
            check_checkpoint(resume, self.out / "last.pt", grid, num_classes)
            model.load_state_dict(resume["model"])
            self.opt.load_state_dict(resume["optimizer"])
            self.history, self.best, self.stale = (
                resume["history"],
                resume["best_val"],
                resume["stale"],
            )
            _set_rng_state(self.rng, resume)
        elif init is not None:
            check_checkpoint(init, self.cfg.init, grid, num_classes)
            model.load_state_dict(init["model"])

    def epoch(self, epoch: int) -> dict:
        """One epoch of training and validation; its row (losses, KL weight, metrics)."""
        cfg, task = self.cfg, self.task
        ramp = min(1.0, epoch / cfg.anneal_epochs) if cfg.anneal_epochs > 0 else 1.0
        kl = cfg.kl_weight * ramp
        losses = []
        bar = tqdm(task.batches(self.rng), desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch")
        task.model.train()
        for batch in bar:
            losses.append(task.loss(batch, kl, self.rng, self.opt))
            bar.set_postfix(loss=f"{losses[-1]:.3f}")
        task.model.eval()
        with torch.no_grad():
            # At the final KL weight, so that validation losses compare across epochs.
            val = [task.loss(b, cfg.kl_weight) for b in task.val_batches()]
        return {
            "epoch": epoch + 1,
            "train_loss": sum(losses) / len(losses),
            "val_loss": sum(val) / len(val),
            "kl": kl,
            **task.metrics(),
        }

    def record(self, epoch: int, row: dict) -> None:
        """Rank the epoch's row by `select` (lower is better: the loss, or the negated mIoU)
        and save the run atomically: last.pt, best.pt when it improved, history.json."""
        self.history.append(row)
        score = _selection_score(self.cfg.select, row["val_loss"], row, self.task.model_key)
        improved = score < self.best
        self.best, self.stale = (score, 0) if improved else (self.best, self.stale + 1)
        extra = {
            "optimizer": self.opt.state_dict(),
            "epoch": epoch,
            "history": self.history,
            "best_val": self.best,  # of `select`: the loss, or minus the mIoU or gain
            "stale": self.stale,
            "train_config": _jsonable(self.cfg),
            "rng": _rng_state(self.rng),
            "torch_rng": torch.get_rng_state(),
        }
        task = self.task
        save_checkpoint(self.out / "last.pt", task.kind, task.model, task.grid, extra)
        if improved:
            save_checkpoint(self.out / "best.pt", task.kind, task.model, task.grid, extra)
        write_json_atomic(self.out / "history.json", self.history)


def _train(cfg: TrainConfig, out: Path, resume: dict | None, init: dict | None) -> dict:
    """The training loop of `train`, from a resume checkpoint or initial weights if given."""
    from torch.utils.tensorboard import SummaryWriter

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    train_set, val_set = SceneDataset(cfg.data), SceneDataset(cfg.val)
    if val_set.grid != train_set.grid or val_set.num_classes != train_set.num_classes:
        raise ValueError(f"val data {cfg.val}: grid/classes differ from training data {cfg.data}")
    task = (ObsTask if cfg.model == "obs" else PushTask)(cfg, train_set, val_set)
    opt = torch.optim.AdamW(task.model.parameters(), lr=cfg.lr, weight_decay=1e-4)
    run = _Run(cfg, out, task, opt, random.Random(cfg.seed))
    run.start(resume, init, train_set.num_classes)
    writer = SummaryWriter(str(out / "tb"))
    start_time = time.time()
    for epoch in range(run.next_epoch, cfg.epochs):
        row = run.epoch(epoch)
        row["seconds"] = round(time.time() - start_time, 1)
        run.record(epoch, row)
        for k, v in row.items():
            if k != "epoch":
                writer.add_scalar(k, v, epoch + 1)
        print(json.dumps(row))
        if run.stale >= cfg.patience:
            print(f"early stop: no better {cfg.select} for {cfg.patience} epochs")
            break
    writer.close()
    slim_checkpoint(out / "best.pt", out / "weights.pt")
    return {"history": run.history, "best_val": run.best, "out": str(out)}


def _jsonable(cfg: TrainConfig) -> dict:
    return {k: str(v) if isinstance(v, Path) else v for k, v in asdict(cfg).items()}


def _rng_state(rng: random.Random) -> list:
    """Python's RNG state as JSON values (a checkpoint holds no pickled objects)."""
    v, state, gauss = rng.getstate()
    return [v, list(state), gauss]


def _set_rng_state(rng: random.Random, ck: dict) -> None:
    """Restore the Python and torch RNG states a checkpoint holds."""
    version, state, gauss = ck["rng"]
    rng.setstate((version, tuple(state), gauss))
    if "torch_rng" in ck:
        torch.set_rng_state(ck["torch_rng"])
