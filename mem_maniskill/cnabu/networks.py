"""CNABU networks: a compact 2D U-Net over the top-down grid with height bins as channels
(paper Sec. III-A), and the two belief updaters built on it.

ObservationCNABU: previous belief + new view evidence -> posterior Beta per voxel and
Dirichlet per cell, including voxels the view did not see (map completion).
All parameters are 1 + softplus(.), so every evidence is >= 1 by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import Evidence


@dataclass
class NetConfig:
    """Architecture of a CNABU network (stored in checkpoints)."""

    height_bins: int = 26
    num_classes: int = 15
    width: int = 48
    """Channels of the first U-Net level (doubled per level)."""
    levels: int = 3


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


class ObservationCNABU(nn.Module):
    """Learned observation update: (belief_{t-1}, evidence_t) -> belief_t."""

    def __init__(self, cfg: NetConfig):
        super().__init__()
        self.cfg = cfg
        feat = 2 * (2 * cfg.height_bins + cfg.num_classes + 1)
        self.net = UNet2D(feat, 2 * cfg.height_bins + cfg.num_classes, cfg.width, cfg.levels)

    def forward(self, belief: Belief, evidence: Evidence) -> Belief:
        x = torch.cat(
            [belief_features(belief), evidence_features(evidence, self.cfg.num_classes)], dim=1
        )
        return params_to_belief(self.net(x), self.cfg.height_bins)
