"""Evidential losses (Sensoy et al. 2018) for Beta occupancy and Dirichlet semantics.

Each is the expected cross-entropy under the predicted distribution plus a KL term that
pulls the evidence of the wrong classes back to the uniform prior; the KL weight is annealed
from 0 by the caller so the network first learns to be right, then to be humble.
"""

from __future__ import annotations

import torch
from torch.special import digamma


def kl_to_uniform(alpha: torch.Tensor, dim: int) -> torch.Tensor:
    """KL(Dir(alpha) || Dir(1, ..., 1)) along `dim`."""
    k = alpha.shape[dim]
    s = alpha.sum(dim=dim, keepdim=True)
    out = (
        torch.lgamma(s).squeeze(dim)
        - torch.lgamma(torch.tensor(float(k), device=alpha.device))
        - torch.lgamma(alpha).sum(dim=dim)
        + ((alpha - 1) * (digamma(alpha) - digamma(s))).sum(dim=dim)
    )
    return out


def dirichlet_loss(
    alpha: torch.Tensor,
    target: torch.Tensor,
    kl_weight: float,
    class_weight: torch.Tensor | None = None,
    dim: int = 1,
) -> torch.Tensor:
    """Mean evidential loss; alpha [.., K, ..] >= 1 along `dim`, target integer labels (one
    dimension fewer). `class_weight` [K] reweights samples by their true class."""
    k = alpha.shape[dim]
    onehot = torch.nn.functional.one_hot(target.long(), k).movedim(-1, dim).to(alpha.dtype)
    s = alpha.sum(dim=dim, keepdim=True)
    nll = (onehot * (digamma(s) - digamma(alpha))).sum(dim=dim)
    alpha_wrong = onehot + (1 - onehot) * alpha
    loss = nll + kl_weight * kl_to_uniform(alpha_wrong, dim)
    if class_weight is not None:
        w = class_weight.to(alpha.device)[target.long()]
        return (loss * w).sum() / w.sum()
    return loss.mean()


def beta_loss(
    alpha: torch.Tensor,
    beta: torch.Tensor,
    occupied: torch.Tensor,
    kl_weight: float,
    occupied_weight: float = 1.0,
) -> torch.Tensor:
    """Evidential loss of Beta(alpha, beta) occupancy against a boolean target (same shape)."""
    params = torch.stack([beta, alpha], dim=-1)  # class 0 free, class 1 occupied
    weight = torch.tensor([1.0, occupied_weight])
    return dirichlet_loss(params, occupied.long(), kl_weight, weight, dim=-1)
