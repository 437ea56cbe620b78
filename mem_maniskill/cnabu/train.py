"""`mem train-cnabu`: train a CNABU network on generated data, with validation every epoch,
TensorBoard logs, atomic checkpoints (config and grid embedded), resume and early stopping.

The observation model is trained as it is used: applied recursively over each scene's view
sequence starting from the prior, with the loss after every update (gradients are cut
between updates to keep CPU training affordable).
"""

from __future__ import annotations

import json
import math
import os
import random
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import torch
from tqdm import tqdm

from mem_maniskill.cnabu.data import SceneDataset, SceneRecord
from mem_maniskill.cnabu.losses import beta_loss, dirichlet_loss
from mem_maniskill.cnabu.networks import NetConfig, ObservationCNABU
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import Evidence, update
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import GroundTruth
from mem_maniskill.mapping.metrics import map_metrics

CHECKPOINT_VERSION = 1


@dataclass
class TrainConfig:
    """`mem train-cnabu`: one model trained on a `mem generate` dataset."""

    model: Literal["obs"] = "obs"
    """Which CNABU: the observation update."""
    data: Path = Path("data/cnabu/train")
    val: Path = Path("data/cnabu/val")
    out: Path = Path("runs/cnabu_obs")
    epochs: int = 15
    batch_size: int = 4
    lr: float = 1e-3
    width: int = 32
    sequence: int = 6
    """Views per training sequence (a random contiguous run of each scene's views)."""
    kl_weight: float = 0.2
    anneal_epochs: int = 5
    """The KL term ramps from 0 to kl_weight over these epochs."""
    occupied_weight: float = 3.0
    """Weight of occupied voxels in the occupancy loss (they are ~15 % of the grid)."""
    patience: int = 4
    """Stop after this many epochs without a better validation loss."""
    resume: bool = False
    """Continue from OUT/last.pt."""
    seed: int = 0
    threads: int = 2
    device: str = "cpu"

    def validate(self) -> None:
        for name in ("epochs", "batch_size", "width", "sequence", "patience", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)}: must be >= 1")
        if self.width % 8:
            raise ValueError(f"width={self.width}: must be a multiple of 8")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"lr={self.lr}: must be a positive number")


def _batch(records: list[SceneRecord], start: list[int], k: int, device: str) -> Evidence:
    ev = [r.evidence(s + k) for r, s in zip(records, start)]
    return Evidence(
        *(
            torch.cat([getattr(e, f) for e in ev]).to(device)
            for f in ("occupied", "free", "semantic")
        )
    )


def _targets(records: list[SceneRecord], device: str) -> tuple[torch.Tensor, torch.Tensor]:
    occ = torch.stack([torch.from_numpy(r.gt_occupancy) for r in records]).to(device)
    sem = torch.stack([torch.from_numpy(r.gt_semantics.astype("int64")) for r in records]).to(
        device
    )
    return occ, sem


def sequence_loss(
    model: ObservationCNABU,
    records: list[SceneRecord],
    start: list[int],
    length: int,
    grid: GridSpec,
    kl: float,
    occupied_weight: float,
    device: str,
    optimizer: torch.optim.Optimizer | None = None,
) -> float:
    """Run the model recursively over `length` views from the prior; step the optimizer after
    each update when given. Returns the mean loss."""
    occ, sem = _targets(records, device)
    belief = Belief.prior(grid, model.cfg.num_classes, len(records), device)
    total = 0.0
    for k in range(length):
        pred = model(belief, _batch(records, start, k, device))
        loss = beta_loss(pred.alpha, pred.beta, occ, kl, occupied_weight) + dirichlet_loss(
            pred.lam, sem, kl
        )
        if optimizer is not None:
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            optimizer.step()
        total += float(loss.detach())
        belief = Belief(pred.alpha.detach(), pred.beta.detach(), pred.lam.detach())
    return total / length


@torch.no_grad()
def evaluate_sequences(
    model: ObservationCNABU, data: SceneDataset, views: int, device: str
) -> dict:
    """Mean metrics after `views` recursive updates, for the model and for classical fusion."""
    model.eval()
    sums: dict[str, float] = {}
    for r in data:
        k = min(views, r.num_views)
        learned = Belief.prior(data.grid, data.num_classes, 1, device)
        classical = learned.clone()
        for i in range(k):
            ev = r.evidence(i)
            ev = Evidence(ev.occupied.to(device), ev.free.to(device), ev.semantic.to(device))
            learned = model(learned, ev)
            classical = update(classical, ev)
        gt = GroundTruth(
            torch.from_numpy(r.gt_occupancy), torch.from_numpy(r.gt_semantics.astype("int64")), None
        )
        for name, b in (("cnabu", learned), ("classical", classical)):
            for m, v in map_metrics(b, gt).items():
                sums[f"{name}/{m}"] = sums.get(f"{name}/{m}", 0.0) + v
    model.train()
    return {k: v / len(data) for k, v in sums.items()}


def save_checkpoint(path: Path, model: ObservationCNABU, grid: GridSpec, extra: dict) -> None:
    """Atomic checkpoint with everything needed to rebuild and check the model."""
    data = {
        "version": CHECKPOINT_VERSION,
        "kind": "obs",
        "net": asdict(model.cfg),
        "grid": {k: v.tolist() for k, v in grid.to_dict().items()},
        "model": model.state_dict(),
        **extra,
    }
    tmp = path.with_suffix(".tmp")
    torch.save(data, tmp)
    os.replace(tmp, path)


def train(cfg: TrainConfig) -> dict:
    """Train; writes OUT/last.pt, OUT/best.pt, OUT/history.json and TensorBoard logs."""
    from torch.utils.tensorboard import SummaryWriter

    cfg.validate()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = random.Random(cfg.seed)
    train_set, val_set = SceneDataset(cfg.data), SceneDataset(cfg.val)
    if val_set.grid != train_set.grid or val_set.num_classes != train_set.num_classes:
        raise ValueError(f"val data {cfg.val}: grid/classes differ from training data {cfg.data}")
    grid = train_set.grid
    net = NetConfig(height_bins=grid.shape[2], num_classes=train_set.num_classes, width=cfg.width)
    model = ObservationCNABU(net).to(cfg.device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=1e-4)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    history: list[dict] = []
    best, epoch0, stale = math.inf, 0, 0
    if cfg.resume and (out / "last.pt").exists():
        ck = load_checkpoint(out / "last.pt", grid, train_set.num_classes)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        history, best, epoch0, stale = ck["history"], ck["best_val"], ck["epoch"] + 1, ck["stale"]
        version, state, gauss = ck["rng"]
        rng.setstate((version, tuple(state), gauss))
    writer = SummaryWriter(str(out / "tb"))
    start_time = time.time()
    for epoch in range(epoch0, cfg.epochs):
        kl = cfg.kl_weight * min(1.0, epoch / max(cfg.anneal_epochs, 1))
        order = list(range(len(train_set)))
        rng.shuffle(order)
        losses = []
        bar = tqdm(
            range(0, len(order), cfg.batch_size),
            desc=f"epoch {epoch + 1}/{cfg.epochs}",
            unit="batch",
        )
        for i in bar:
            recs = [train_set.records[j] for j in order[i : i + cfg.batch_size]]
            length = min(cfg.sequence, min(r.num_views for r in recs))
            start = [rng.randint(0, r.num_views - length) for r in recs]
            losses.append(
                sequence_loss(
                    model, recs, start, length, grid, kl, cfg.occupied_weight, cfg.device, opt
                )
            )
            bar.set_postfix(loss=f"{losses[-1]:.3f}")
        val_loss = _val_loss(model, val_set, cfg, kl)
        metrics = evaluate_sequences(model, val_set, 10, cfg.device)
        row = {
            "epoch": epoch + 1,
            "train_loss": sum(losses) / len(losses),
            "val_loss": val_loss,
            "kl": kl,
            "seconds": round(time.time() - start_time, 1),
            **metrics,
        }
        history.append(row)
        for k, v in row.items():
            if k != "epoch":
                writer.add_scalar(k, v, epoch + 1)
        improved = val_loss < best
        best, stale = (val_loss, 0) if improved else (best, stale + 1)
        extra = {
            "optimizer": opt.state_dict(),
            "epoch": epoch,
            "history": history,
            "best_val": best,
            "stale": stale,
            "train_config": _jsonable(cfg),
            "rng": _rng_state(rng),
        }
        save_checkpoint(out / "last.pt", model, grid, extra)
        if improved:
            save_checkpoint(out / "best.pt", model, grid, extra)
        (out / "history.json").write_text(json.dumps(history, indent=1))
        print(json.dumps(row))
        if stale >= cfg.patience:
            print(f"early stop: no better validation loss for {cfg.patience} epochs")
            break
    writer.close()
    return {"history": history, "best_val": best, "out": str(out)}


@torch.no_grad()
def _val_loss(model: ObservationCNABU, data: SceneDataset, cfg: TrainConfig, kl: float) -> float:
    model.eval()
    vals = []
    for i in range(0, len(data), cfg.batch_size):
        recs = data.records[i : i + cfg.batch_size]
        length = min(r.num_views for r in recs)
        vals.append(
            sequence_loss(
                model, recs, [0] * len(recs), length, data.grid, kl, cfg.occupied_weight, cfg.device
            )
        )
    model.train()
    return sum(vals) / len(vals)


def load_checkpoint(
    path: str | os.PathLike, grid: GridSpec | None = None, num_classes: int | None = None
) -> dict:
    """Read a CNABU checkpoint, checking its version, grid and class count when given."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"CNABU checkpoint {path} not found")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises several types for corrupt files
        raise ValueError(
            f"{path}: not a readable CNABU checkpoint ({type(e).__name__}: {e})"
        ) from e
    if not isinstance(ck, dict) or ck.get("version") != CHECKPOINT_VERSION or "model" not in ck:
        raise ValueError(f"{path}: not a CNABU checkpoint of version {CHECKPOINT_VERSION}")
    ck_grid = GridSpec.from_dict(ck["grid"])
    if grid is not None and ck_grid != grid:
        raise ValueError(f"{path}: checkpoint grid {ck_grid} does not match {grid}")
    if num_classes is not None and ck["net"]["num_classes"] != num_classes:
        raise ValueError(
            f"{path}: checkpoint has {ck['net']['num_classes']} classes, data has {num_classes}"
        )
    return ck


def _jsonable(cfg: TrainConfig) -> dict:
    return {k: str(v) if isinstance(v, Path) else v for k, v in asdict(cfg).items()}


def _rng_state(rng: random.Random) -> list:
    v, state, gauss = rng.getstate()
    return [v, list(state), gauss]
