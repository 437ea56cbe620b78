"""Belief: the evidential map, Beta occupancy per voxel and Dirichlet semantics per 2D cell.

Paper Sec. III-A: occupancy O ~ Beta(alpha, beta) with mean alpha / (alpha + beta) and
uncertainty u_o = Var[Beta]; semantics S ~ Dir(lambda_1..lambda_N) with class probabilities
lambda_n / S and uncertainty u_s = N / S. Prior: Beta(1, 1) and Dir(1, ..., 1).
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass

import numpy as np
import torch

from mem_maniskill.fileio import save_atomic
from mem_maniskill.mapping.grid import GridSpec

PRIOR_VARIANCE = 1.0 / 12.0
"""Var[Beta(1, 1)]: the occupancy uncertainty u_o of the uninformed prior (its maximum)."""
SHOWN_TOLERANCE = 1e-3
"""A class whose Dirichlet evidence exceeds the prior's 1 by more than this somewhere has
been shown (`Belief.shown_classes`); a network's softplus never returns exactly 1."""


@dataclass
class Belief:
    """alpha, beta: [B, X, Y, Z]; lam: [B, C, X, Y]. All parameters are >= 1 by construction."""

    alpha: torch.Tensor
    beta: torch.Tensor
    lam: torch.Tensor

    def __post_init__(self) -> None:
        if self.alpha.shape != self.beta.shape or self.alpha.ndim != 4:
            raise ValueError(
                f"alpha/beta: need equal [B, X, Y, Z] shapes, got {tuple(self.alpha.shape)} and "
                f"{tuple(self.beta.shape)}"
            )
        b, x, y, _ = self.alpha.shape
        if self.lam.ndim != 4 or (self.lam.shape[0], *self.lam.shape[2:]) != (b, x, y):
            raise ValueError(f"lam: need [{b}, C, {x}, {y}], got {tuple(self.lam.shape)}")

    @classmethod
    def prior(
        cls,
        grid: GridSpec,
        num_classes: int,
        batch_size: int = 1,
        device: str | torch.device = "cpu",
    ) -> Belief:
        """The uninformed belief: Beta(1, 1) everywhere and Dir(1, ..., 1) in every cell."""
        x, y, z = grid.shape
        ones = torch.ones(batch_size, x, y, z, device=device)
        return cls(ones, ones.clone(), torch.ones(batch_size, num_classes, x, y, device=device))

    @property
    def num_classes(self) -> int:
        return self.lam.shape[1]

    @classmethod
    def cat(cls, beliefs: list[Belief]) -> Belief:
        """The beliefs' batches concatenated, in order."""
        return cls(*(torch.cat([getattr(b, k) for b in beliefs]) for k in ("alpha", "beta", "lam")))

    def element(self, i: int) -> Belief:
        """Batch element i, as a batch of one."""
        return Belief(self.alpha[i : i + 1], self.beta[i : i + 1], self.lam[i : i + 1])

    def clone(self) -> Belief:
        return Belief(self.alpha.clone(), self.beta.clone(), self.lam.clone())

    def with_occupancy_evidence_scaled(self, keep: torch.Tensor) -> Belief:
        """The belief with each column's occupancy evidence (alpha - 1, beta - 1) scaled by
        `keep` [B, X, Y] in [0, 1]: 0 returns those voxels to the uniform prior, 1 keeps them.
        The expected occupancy keeps its side of 0.5, so the thresholded map is unchanged."""
        k = keep.clamp(0, 1)[..., None]
        return Belief(1 + (self.alpha - 1) * k, 1 + (self.beta - 1) * k, self.lam)

    def with_columns_forgotten(self, mask: torch.Tensor) -> Belief:
        """The belief with the columns where `mask` [B, X, Y] is true back at the uniform
        prior (no occupancy or semantic evidence), the others kept."""
        m = mask.to(device=self.alpha.device, dtype=torch.bool)
        one = torch.ones((), dtype=self.alpha.dtype, device=self.alpha.device)
        return Belief(
            torch.where(m[..., None], one, self.alpha),
            torch.where(m[..., None], one, self.beta),
            torch.where(m[:, None], one.to(self.lam.dtype), self.lam),
        )

    def shown_classes(self) -> torch.Tensor:
        """[B, C] bool: the classes with evidence in some cell (lambda above the prior's 1 by
        more than `SHOWN_TOLERANCE`); background always counts as shown."""
        shown = (self.lam > 1.0 + SHOWN_TOLERANCE).flatten(2).any(-1)
        shown[:, 0] = True
        return shown

    def with_unshown_classes_at_prior(self, shown: torch.Tensor) -> Belief:
        """The belief with every class not in `shown` [B, C] back at the prior's evidence 1
        in every cell: such a class wins no cell against any class with evidence."""
        keep = shown.to(device=self.lam.device, dtype=torch.bool)[:, :, None, None]
        return Belief(self.alpha, self.beta, torch.where(keep, self.lam, torch.ones_like(self.lam)))

    def occupancy_prob(self) -> torch.Tensor:
        """Expected occupancy E[Beta] per voxel, [B, X, Y, Z]."""
        return self.alpha / (self.alpha + self.beta)

    def occupancy_uncertainty(self) -> torch.Tensor:
        """u_o = Var[Beta(alpha, beta)] per voxel, [B, X, Y, Z] (0.0833 at the prior)."""
        s = self.alpha + self.beta
        return self.alpha * self.beta / (s * s * (s + 1.0))

    def class_probs(self) -> torch.Tensor:
        """Expected class probabilities lambda_n / S, [B, C, X, Y]."""
        return self.lam / self.lam.sum(dim=1, keepdim=True)

    def semantic_uncertainty(self) -> torch.Tensor:
        """u_s = N / S per cell, [B, X, Y] (1 at the prior, -> 0 with evidence)."""
        return self.num_classes / self.lam.sum(dim=1)

    def occupancy_map(self) -> torch.Tensor:
        """Hard occupancy, [B, X, Y, Z] bool: expected occupancy above 0.5."""
        return self.alpha > self.beta

    def semantic_map(self) -> torch.Tensor:
        """Hard labels argmax_n lambda_n / S, [B, X, Y] int64 (ties go to background)."""
        return self.lam.argmax(dim=1)

    def to(self, device: str | torch.device) -> Belief:
        return Belief(self.alpha.to(device), self.beta.to(device), self.lam.to(device))

    def save_npz(self, path: str | os.PathLike, grid: GridSpec) -> None:
        """Write `alpha`, `beta`, `lam` and the grid spec; atomic (tmp file + rename)."""
        arrays = {"alpha": self.alpha, "beta": self.beta, "lam": self.lam}
        save_atomic(
            path,
            lambda tmp: np.savez_compressed(
                tmp, **{k: v.cpu().numpy() for k, v in arrays.items()}, **grid.to_dict()
            ),
        )

    @classmethod
    def load_npz(cls, path: str | os.PathLike) -> tuple[Belief, GridSpec]:
        """Read a belief written by `save_npz`; raises ValueError for a malformed file."""
        try:
            f = np.load(path, allow_pickle=False)
        except (OSError, ValueError, zipfile.BadZipFile) as e:
            raise ValueError(f"{path}: not a readable belief .npz file ({e})") from e
        with f:
            if not hasattr(f, "files"):
                raise ValueError(f"{path}: not a belief .npz file (a single array)")
            missing = {"alpha", "beta", "lam", "origin", "voxel_size", "shape"} - set(f.files)
            if missing:
                raise ValueError(f"{path}: not a belief file, missing {sorted(missing)}")
            grid = GridSpec.from_dict(f)
            belief = cls(*(torch.from_numpy(f[k]) for k in ("alpha", "beta", "lam")))
        if tuple(belief.alpha.shape[1:]) != grid.shape:
            raise ValueError(
                f"{path}: alpha shape {tuple(belief.alpha.shape)} != grid {grid.shape}"
            )
        return belief, grid
