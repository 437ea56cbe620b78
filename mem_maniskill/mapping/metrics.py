"""Map quality: occupancy mIoU, semantic mIoU and expected calibration error (ECE).

The semantic mIoU of one scene averages over the classes present in the prediction or the
ground truth (`sem_miou`): a single stray cell of a class the scene does not contain adds a
class with IoU 0, which lowers a 9-class scene by about 0.07. `sem_miou_gt` averages over the
ground truth's classes only (stray cells still count, as errors in the union of the class
they belong to), so it measures how well the scene's objects are mapped without that jump.
"""

from __future__ import annotations

from typing import Literal

import torch

from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.ground_truth import GroundTruth


def miou(
    pred: torch.Tensor,
    target: torch.Tensor,
    num_classes: int,
    classes: Literal["present", "target"] = "present",
) -> float:
    """Mean IoU over the classes present in the prediction or the target (`present`), or
    over those of the target only (`target`)."""
    if classes not in ("present", "target"):
        raise ValueError(f"classes={classes!r}: allowed 'present', 'target'")
    if pred.shape != target.shape:
        raise ValueError(f"pred shape {tuple(pred.shape)} != target {tuple(target.shape)}")
    p, t = pred.reshape(-1).long(), target.reshape(-1).long()
    idx = t * num_classes + p
    conf = torch.bincount(idx, minlength=num_classes * num_classes).view(num_classes, num_classes)
    inter = conf.diag().double()
    union = conf.sum(0).double() + conf.sum(1).double() - inter
    present = union > 0 if classes == "present" else conf.sum(1) > 0
    return float((inter[present] / union[present]).mean()) if present.any() else 1.0


def ece(confidence: torch.Tensor, correct: torch.Tensor, bins: int = 10) -> float:
    """Expected calibration error: |accuracy - confidence| per confidence bin, weighted by size."""
    c = confidence.reshape(-1).double()
    ok = correct.reshape(-1).double()
    b = torch.clamp((c * bins).long(), max=bins - 1)
    conf_sum = torch.bincount(b, weights=c, minlength=bins)
    acc_sum = torch.bincount(b, weights=ok, minlength=bins)
    return float((conf_sum - acc_sum).abs().sum() / max(c.numel(), 1))


def map_metrics(belief: Belief, gt: GroundTruth, index: int = 0) -> dict[str, float]:
    """`occ_miou`, `sem_miou`, `sem_miou_gt`, `occ_ece`, `sem_ece` of environment `index` of a
    batched belief."""
    p_occ = belief.occupancy_prob()[index]
    occ_pred = belief.occupancy_map()[index]
    occ_gt = gt.occupancy.to(occ_pred.device)
    probs = belief.class_probs()[index]
    sem_pred = probs.argmax(dim=0)
    sem_gt = gt.semantics.to(sem_pred.device)
    conf_occ = torch.where(occ_pred, p_occ, 1 - p_occ)
    return {
        "occ_miou": miou(occ_pred, occ_gt, 2),
        "sem_miou": miou(sem_pred, sem_gt, belief.num_classes),
        "sem_miou_gt": miou(sem_pred, sem_gt, belief.num_classes, "target"),
        "occ_ece": ece(conf_occ, occ_pred == occ_gt),
        "sem_ece": ece(probs.max(dim=0).values, sem_pred == sem_gt),
    }
