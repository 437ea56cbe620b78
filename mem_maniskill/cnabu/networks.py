"""CNABU networks: a compact 2D U-Net over the top-down grid with height bins as channels
(paper Sec. III-A), and the two belief updaters built on it.

ObservationCNABU: previous belief + new view evidence -> posterior Beta per voxel and
Dirichlet per cell, including voxels the view did not see (map completion).
PushCNABU: belief + push (swept footprint, start, end, direction) -> post-push belief and a
per-cell P(changed); either a correction on top of the rigid push prediction
(`mapping.push_prior`, base "rigid") or a free prediction blended with the prior by P(changed)
(base "prior", the first shipped model).
All parameters are 1 + softplus(.), so every evidence is >= 1 by construction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import Evidence, update
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.swept import SweptVolume, swept_cells


@dataclass
class NetConfig:
    """Architecture of a CNABU network (stored in checkpoints)."""

    height_bins: int = 26
    num_classes: int = 15
    width: int = 48
    """Channels of the first U-Net level (doubled per level)."""
    levels: int = 3
    base: Literal["prior", "rigid"] = "prior"
    """PushCNABU only: "rigid" (correction on top of `rigid_push`) or "prior" (prediction
    blended with the pre-push belief by P(changed)); checkpoints without it are "prior"."""


def belief_features(belief: Belief) -> torch.Tensor:
    """[B, 2Z + C + 1, X, Y]: occupancy mean and evidence per bin, class probs, log S."""
    p = belief.occupancy_prob().permute(0, 3, 1, 2)
    ev = torch.log1p(belief.alpha + belief.beta - 2).permute(0, 3, 1, 2) / 4
    s = belief.lam.sum(dim=1, keepdim=True)
    return torch.cat([2 * p - 1, ev, belief.lam / s, torch.log(s / belief.num_classes) / 4], dim=1)


def evidence_features(evidence: Evidence, num_classes: int) -> torch.Tensor:
    """[B, 2Z + C + 1, X, Y]: occupied and free bits per bin, observed label one-hot, seen."""
    occ = evidence.occupied.float().permute(0, 3, 1, 2)
    free = evidence.free.float().permute(0, 3, 1, 2)
    seen = (evidence.semantic >= 0).float()[:, None]
    onehot = F.one_hot(evidence.semantic.clamp(min=0), num_classes).permute(0, 3, 1, 2).float()
    return torch.cat([occ, free, onehot * seen, seen], dim=1)


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1),
        nn.GroupNorm(8, cout),
        nn.LeakyReLU(0.1),
        nn.Conv2d(cout, cout, 3, padding=1),
        nn.GroupNorm(8, cout),
        nn.LeakyReLU(0.1),
    )


class UNet2D(nn.Module):
    """Encoder-decoder with skip connections; input sides must be divisible by 2^(levels-1)."""

    def __init__(self, cin: int, cout: int, width: int, levels: int):
        super().__init__()
        chans = [width * 2**i for i in range(levels)]
        self.down = nn.ModuleList(
            [_block(cin, chans[0])] + [_block(chans[i - 1], chans[i]) for i in range(1, levels)]
        )
        self.up = nn.ModuleList(
            [
                nn.ConvTranspose2d(chans[i], chans[i - 1], 2, stride=2)
                for i in range(levels - 1, 0, -1)
            ]
        )
        self.merge = nn.ModuleList(
            [_block(2 * chans[i - 1], chans[i - 1]) for i in range(levels - 1, 0, -1)]
        )
        self.head = nn.Conv2d(chans[0], cout, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Channels-last: oneDNN's convolutions and max pooling on the CPU are faster in it
        # (an observation update measured 13.9 -> 11.3 ms on one thread); cuDNN takes it too.
        x = x.contiguous(memory_format=torch.channels_last)
        skips = []
        for i, block in enumerate(self.down):
            x = block(x if i == 0 else F.max_pool2d(x, 2))
            skips.append(x)
        for up, merge, skip in zip(self.up, self.merge, reversed(skips[:-1])):
            x = merge(torch.cat([up(x), skip], dim=1))
        return self.head(x)


def params_to_belief(out: torch.Tensor, z: int) -> Belief:
    """Network output [B, 2Z + C, X, Y] -> Belief with all parameters >= 1."""
    ev = 1.0 + F.softplus(out)
    alpha = ev[:, :z].permute(0, 2, 3, 1)
    beta = ev[:, z : 2 * z].permute(0, 2, 3, 1)
    return Belief(alpha.contiguous(), beta.contiguous(), ev[:, 2 * z :].contiguous())


def _inverse_softplus(y: torch.Tensor) -> torch.Tensor:
    y = y.clamp(min=1e-4)
    return y + torch.log(-torch.expm1(-y))


def belief_params(belief: Belief) -> torch.Tensor:
    """Belief -> [B, 2Z + C, X, Y] pre-activations that `params_to_belief` maps back to it."""
    alpha = belief.alpha.permute(0, 3, 1, 2)
    beta = belief.beta.permute(0, 3, 1, 2)
    return _inverse_softplus(torch.cat([alpha, beta, belief.lam], dim=1) - 1.0)


class ObservationCNABU(nn.Module):
    """Learned observation update: (belief_{t-1}, evidence_t) -> belief_t.

    The network predicts a correction on top of the classical conjugate update (in the
    softplus pre-activation space) and starts as exactly that update (zero-initialised head),
    so it learns map completion and calibration instead of re-learning the sensor model.
    """

    def __init__(self, cfg: NetConfig):
        super().__init__()
        self.cfg = cfg
        feat = 2 * (2 * cfg.height_bins + cfg.num_classes + 1)
        self.net = UNet2D(feat, 2 * cfg.height_bins + cfg.num_classes, cfg.width, cfg.levels)
        nn.init.zeros_(self.net.head.weight)
        nn.init.zeros_(self.net.head.bias)

    def forward(self, belief: Belief, evidence: Evidence) -> Belief:
        x = torch.cat(
            [belief_features(belief), evidence_features(evidence, self.cfg.num_classes)], dim=1
        )
        base = belief_params(update(belief, evidence))
        return params_to_belief(base + self.net(x), self.cfg.height_bins)


def push_maps(sv: SweptVolume, grid: GridSpec) -> torch.Tensor:
    """[5, X, Y] push encoding: swept footprint, start and end blobs, direction (dx, dy) on
    the footprint."""
    swept = swept_cells(sv, grid).float()
    start, end = torch.tensor(sv.start), torch.tensor(sv.end)
    c = grid.centers()[:, :, 0, :2]
    sigma = 2 * grid.voxel_size + sv.width / 4

    def blob(p: torch.Tensor) -> torch.Tensor:
        return torch.exp(-((c - p.float()) ** 2).sum(-1) / (2 * sigma**2))

    d = (end - start).float()
    d = d / d.norm().clamp(min=1e-9)
    return torch.stack([swept, blob(start), blob(end), swept * d[0], swept * d[1]])


class PushCNABU(nn.Module):
    """Learned manipulation update: (belief, push) -> post-push belief and P(changed) per cell.

    base "rigid": sees the belief, the rigid prediction and the push, and predicts a correction
    of the rigid prediction's parameters (zero-initialised head: it starts as exactly
    `rigid_push`); P(changed) is a trained side output. base "prior": the prediction is blended
    with the pre-push belief by P(changed), so cells the push leaves alone keep their belief.
    """

    def __init__(self, cfg: NetConfig):
        super().__init__()
        if cfg.base not in ("prior", "rigid"):
            raise ValueError(f"base={cfg.base!r}: allowed 'prior', 'rigid'")
        self.cfg = cfg
        belief_feat = 2 * cfg.height_bins + cfg.num_classes + 1
        feat = (2 if cfg.base == "rigid" else 1) * belief_feat + 5
        self.net = UNet2D(feat, 2 * cfg.height_bins + cfg.num_classes + 1, cfg.width, cfg.levels)
        if cfg.base == "rigid":
            nn.init.zeros_(self.net.head.weight)
            nn.init.zeros_(self.net.head.bias)

    def forward(
        self, belief: Belief, maps: torch.Tensor, rigid: Belief | None = None
    ) -> tuple[Belief, torch.Tensor]:
        """maps [B, 5, X, Y] from `push_maps`, rigid: `rigid_push` of the belief (base "rigid")
        -> (post-push belief, P(changed) [B, X, Y])."""
        z = self.cfg.height_bins
        if self.cfg.base == "rigid":
            if rigid is None:
                raise ValueError("a base='rigid' PushCNABU needs the rigid prediction (rigid=)")
            x = torch.cat([belief_features(belief), belief_features(rigid), maps], dim=1)
            out = self.net(x)
            pred = params_to_belief(belief_params(rigid) + out[:, :-1], z)
            return pred, torch.sigmoid(out[:, -1])
        out = self.net(torch.cat([belief_features(belief), maps], dim=1))
        pred = params_to_belief(out[:, :-1], z)
        p = torch.sigmoid(out[:, -1])
        p3 = p[..., None]
        blended = Belief(
            p3 * pred.alpha + (1 - p3) * belief.alpha,
            p3 * pred.beta + (1 - p3) * belief.beta,
            p[:, None] * pred.lam + (1 - p[:, None]) * belief.lam,
        )
        return blended, p
