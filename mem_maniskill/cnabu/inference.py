"""Loading trained CNABU models and applying them as belief updaters.

`load_observation_updater()` reads the shipped weights (`assets/weights/cnabu_obs.pt`) or a
given checkpoint; a missing or corrupt file raises a clear error, and the classical update
(`mapping.fusion.update`) stays available as `ClassicalUpdater`.

Classes no frame has shown (`unshown_classes="prior"`, the default): the networks' evidence
is 1 + softplus(.), so every class keeps a sliver of it in every cell, and where no class
has more (cells no view reached) a class the scene does not hold can take the cell; over a
long episode such cells spread, and one cell of such a class costs the semantic mIoU a whole
class. So a class gets evidence from the networks only once a frame has shown it somewhere
(or the belief already holds it): the observation update keeps every other class at the
prior's evidence 1 in every cell, and a push, which moves objects and shows nothing, keeps
those the pre-push belief did not hold. "learned": the networks' evidence as it is.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import torch

from mem_maniskill.cnabu.checkpoint import load_checkpoint
from mem_maniskill.cnabu.networks import NetConfig, ObservationCNABU, PushCNABU, push_maps
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import Evidence, FusionConfig, update
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.post_push import PostPushGate, affected_columns, gated_belief
from mem_maniskill.mapping.push_prior import rigid_push
from mem_maniskill.mapping.swept import SweptVolume, swept_cells
from mem_maniskill.resources import asset_path

WEIGHTS_DIR = asset_path("weights")
UnshownClasses = Literal["prior", "learned"]
UNSHOWN_CLASSES = ("prior", "learned")


def check_unshown_classes(value: str) -> None:
    """ValueError naming the field unless `value` is one of `UNSHOWN_CLASSES`."""
    if value not in UNSHOWN_CLASSES:
        raise ValueError(f"unshown_classes={value!r}: allowed {', '.join(UNSHOWN_CLASSES)}")


def default_weights(kind: str = "obs") -> Path:
    """Path of the shipped weights of a CNABU model (`obs` or `push`)."""
    if kind not in ("obs", "push"):
        raise ValueError(f"kind={kind!r}: allowed 'obs', 'push'")
    return WEIGHTS_DIR / f"cnabu_{kind}.pt"


class ClassicalUpdater:
    """The non-learned conjugate update, with the same interface as the CNABU updater."""

    name = "classical"

    def __init__(self, grid: GridSpec, config: FusionConfig | None = None):
        self.grid = grid
        self.config = config or FusionConfig()

    def update(self, belief: Belief, evidence: Evidence) -> Belief:
        return update(belief, evidence, self.config)


class CNABUUpdater:
    """The learned observation update on the grid it was trained for."""

    name = "cnabu"

    def __init__(
        self,
        model: ObservationCNABU,
        grid: GridSpec,
        device: str = "cpu",
        unshown_classes: UnshownClasses = "prior",
    ):
        check_unshown_classes(unshown_classes)
        self.model = model.to(device, memory_format=torch.channels_last).eval()
        self.grid = grid
        self.device = device
        self.unshown_classes = unshown_classes

    def update(self, belief: Belief, evidence: Evidence) -> Belief:
        if tuple(belief.alpha.shape[1:]) != self.grid.shape:
            raise ValueError(
                f"belief grid {tuple(belief.alpha.shape[1:])} != model grid {self.grid.shape}"
            )
        ev = Evidence(
            evidence.occupied.to(self.device),
            evidence.free.to(self.device),
            evidence.semantic.to(self.device),
        )
        with torch.inference_mode():
            b = belief.to(self.device)
            out = self.model(b, ev)
            if self.unshown_classes == "prior":
                shown = b.shown_classes() | _labels_in(ev, b.num_classes)
                out = out.with_unshown_classes_at_prior(shown)
        return out.clone()  # a normal tensor: callers may change it in place or train on it


def _labels_in(evidence: Evidence, num_classes: int) -> torch.Tensor:
    """[B, C] bool: the labels the frame saw in some cell."""
    sem = evidence.semantic.flatten(1)
    seen = torch.zeros(sem.shape[0], num_classes, dtype=torch.bool, device=sem.device)
    rows = torch.arange(sem.shape[0], device=sem.device)[:, None].expand_as(sem)
    ok = sem >= 0
    seen[rows[ok], sem[ok]] = True
    return seen


def _load(path: str | os.PathLike | None, kind: str, cls):
    path = Path(path) if path is not None else default_weights(kind)
    if not path.is_file():
        raise FileNotFoundError(
            f"CNABU weights {path} not found; train them with `mem train-cnabu --model {kind}` "
            "or use the classical updater"
        )
    ck = load_checkpoint(path, kind=kind)
    model = cls(NetConfig(**ck["net"]))
    try:
        model.load_state_dict({k: v.float() for k, v in ck["model"].items()})
    except RuntimeError as e:
        raise ValueError(f"{path}: weights do not fit the stored architecture ({e})") from e
    return model, GridSpec.from_dict(ck["grid"])


def load_observation_updater(
    path: str | os.PathLike | None = None,
    device: str = "cpu",
    unshown_classes: UnshownClasses = "prior",
) -> CNABUUpdater:
    """The observation CNABU from `path` (default: the shipped weights)."""
    model, grid = _load(path, "obs", ObservationCNABU)
    return CNABUUpdater(model, grid, device, unshown_classes)


class PushPredictor:
    """The manipulation CNABU: belief + push -> post-push belief and P(changed) per cell.

    `gate`: the post-push belief is `mapping.post_push.gated_belief` of the prediction (the
    pre-push belief wherever the push can change nothing, the prediction weighted by
    P(changed) where it can); None: the network's prediction as it is.

    `temper_occupancy`: scale each column's predicted occupancy evidence by 1 - P(changed).
    The network is most confident exactly where the scene changed; tempered, the post-push
    map keeps its argmax and is better calibrated, so that the next views can overwrite what
    the push may have moved. Off by default.

    `unshown_classes`: "prior" keeps every class the pre-push belief holds nowhere at the
    prior's evidence (a push shows nothing); "learned": the network's evidence."""

    def __init__(
        self,
        model: PushCNABU,
        grid: GridSpec,
        device: str = "cpu",
        temper_occupancy: bool = False,
        gate: PostPushGate | None = None,
        unshown_classes: UnshownClasses = "prior",
    ):
        if gate is not None:
            gate.validate()
        check_unshown_classes(unshown_classes)
        self.unshown_classes = unshown_classes
        self.model = model.to(device, memory_format=torch.channels_last).eval()
        self.grid = grid
        self.device = device
        self.temper_occupancy = temper_occupancy
        self.gate = gate

    def predict(self, belief: Belief, swept: SweptVolume) -> tuple[Belief, torch.Tensor]:
        """`swept`: what the gripper sweeps in the push (as `PushResult.swept`), the same for
        every batch element of `belief`."""
        b = belief.to(self.device)
        return self._predict(b, [swept] * b.alpha.shape[0])

    def predict_pushes(
        self, belief: Belief, swept: Sequence[SweptVolume]
    ) -> tuple[Belief, torch.Tensor]:
        """Post-push beliefs [P] and P(changed) [P, X, Y] of one belief (batch 1) under P
        pushes, in one forward pass (each batch element as `predict` would give it)."""
        if belief.alpha.shape[0] != 1:
            raise ValueError(f"belief: expected a batch of 1, got {belief.alpha.shape[0]}")
        if not swept:
            raise ValueError("swept: need at least one push")
        b = belief.to(self.device)
        return self._predict(Belief.cat([b] * len(swept)), list(swept))

    def _predict(self, before: Belief, swept: list[SweptVolume]) -> tuple[Belief, torch.Tensor]:
        """Batch element i of `before` under push `swept[i]`; normal tensors out (callers may
        change them in place or train on them)."""
        with torch.inference_mode():
            maps = torch.stack([push_maps(s, self.grid) for s in swept]).to(self.device)
            rigid = None
            if self.model.cfg.base == "rigid" or self.gate is not None:
                rigid = Belief.cat(
                    [rigid_push(before.element(i), s, self.grid) for i, s in enumerate(swept)]
                )
            pred, p_changed = self.model(
                before, maps, rigid if self.model.cfg.base == "rigid" else None
            )
            if self.gate is not None:
                cells = torch.stack([swept_cells(s, self.grid) for s in swept])
                region = affected_columns(before, rigid, cells, self.gate.margin)
                source = pred if self.gate.source == "model" else rigid
                pred = gated_belief(before, source, p_changed, region, self.gate)
            if self.temper_occupancy:
                pred = pred.with_occupancy_evidence_scaled(1 - p_changed)
            if self.unshown_classes == "prior":
                pred = pred.with_unshown_classes_at_prior(before.shown_classes())
        return pred.clone(), p_changed.clone()


def load_push_predictor(
    path: str | os.PathLike | None = None,
    device: str = "cpu",
    temper_occupancy: bool = False,
    gate: PostPushGate | None = None,
    unshown_classes: UnshownClasses = "prior",
) -> PushPredictor:
    """The manipulation CNABU from `path` (default: the shipped weights); `gate`: its
    predictions gated (`PushPredictor`)."""
    model, grid = _load(path, "push", PushCNABU)
    return PushPredictor(model, grid, device, temper_occupancy, gate, unshown_classes)
