"""View sets: the continuous 6D view action space and the fixed set of 300 views.

An action is (x_cam, y_cam, z_cam, x_target, y_target, z_target) in [-1, 1]^6, rescaled to a
0.8 x 0.2 x 0.2 m box in front of the shelf (camera position) and a box of the same size
inside it (look-at target), paper Sec. III-B. The fixed set (POMDP baseline) is 100 positions
on a curved 10 x 10 grid in front of the shelf times 3 look-at targets (left, centre, right).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import torch

from mem_maniskill.geometry.shelf import ShelfGeometry


@dataclass
class ViewSpace:
    """Physical limits of the view action space, relative to the shelf's front edge and board."""

    camera_size: tuple[float, float, float] = (0.8, 0.2, 0.2)
    camera_offset: tuple[float, float] = (-0.30, 0.06)
    """(y from the front edge, z from the board) of the camera box's min corner (m)."""
    target_size: tuple[float, float, float] = (0.8, 0.2, 0.2)
    target_offset: tuple[float, float] = (0.10, 0.0)
    """(y from the front edge, z from the board) of the target box's min corner (m)."""

    def boxes(self, shelf: ShelfGeometry) -> tuple[torch.Tensor, torch.Tensor]:
        """(low, high) corners [6] of the camera box followed by the target box (world, m)."""
        lo, hi = [], []
        for size, (dy, dz) in (
            (self.camera_size, self.camera_offset),
            (self.target_size, self.target_offset),
        ):
            lo += [-size[0] / 2, shelf.front_y + dy, shelf.board_z + dz]
            hi += [size[0] / 2, shelf.front_y + dy + size[1], shelf.board_z + dz + size[2]]
        return torch.tensor(lo), torch.tensor(hi)

    def to_world(
        self, action: torch.Tensor, shelf: ShelfGeometry
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised actions [B, 6] -> camera positions [B, 3] and look-at targets [B, 3]."""
        action = torch.as_tensor(action, dtype=torch.float32)
        if action.ndim == 1:
            action = action[None]
        if action.shape[-1] != 6:
            raise ValueError(f"action: expected 6 components, got shape {tuple(action.shape)}")
        if not torch.isfinite(action).all():
            raise ValueError("action: contains NaN or inf")
        if (action.abs() > 1 + 1e-6).any():
            raise ValueError(
                "action: components must lie in [-1, 1], got max |a| = "
                f"{float(action.abs().max()):.3f}"
            )
        lo, hi = self.boxes(shelf)
        world = lo + (action + 1) / 2 * (hi - lo)
        return world[:, :3], world[:, 3:]

    def to_action(
        self, position: torch.Tensor, target: torch.Tensor, shelf: ShelfGeometry
    ) -> torch.Tensor:
        """Inverse of `to_world`; positions outside the boxes map outside [-1, 1]."""
        lo, hi = self.boxes(shelf)
        world = torch.cat(
            [torch.as_tensor(position).reshape(-1, 3), torch.as_tensor(target).reshape(-1, 3)], -1
        )
        return (world.float() - lo) / (hi - lo) * 2 - 1


def view_separation(
    position: torch.Tensor,
    direction: torch.Tensor,
    past_position: torch.Tensor,
    past_direction: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(distance [A, B] in m, angle [A, B] in rad) between views A (camera positions [A, 3],
    unit view directions [A, 3]) and views B: how far apart two views are, for the NBV
    reward's repeat penalty and the planners' repeat avoidance."""
    distance = (past_position[None] - position[:, None]).norm(dim=-1)
    cos = (past_direction[None] * direction[:, None]).sum(-1).clamp(-1, 1)
    return distance, torch.acos(cos)


def fixed_views(shelf: ShelfGeometry) -> tuple[torch.Tensor, torch.Tensor]:
    """The fixed view set `shelf.views`: positions [rows*cols*3, 3] and targets [same, 3]
    (world, m).

    Positions lie on an arc (radius 0.45 m around the compartment centre) spanning +-40 deg,
    at 10 heights from 0.06 to 0.26 m above the board; each looks at the left, centre and
    right of the compartment (+-0.3 of its width), 8 cm above the board (the defaults of
    `FixedViewSet`). Order: height, arc angle, target.
    """
    v = shelf.views
    cx, cy = 0.0, shelf.front_y + shelf.depth / 2
    angles = torch.linspace(-math.radians(v.arc_deg), math.radians(v.arc_deg), v.cols)
    heights = shelf.board_z + torch.linspace(*v.heights, v.rows)
    xs = cx + v.radius * torch.sin(angles)
    ys = cy - v.radius * torch.cos(angles)
    side = shelf.width * v.target_x
    targets = torch.tensor([[x, cy, shelf.board_z + v.target_height] for x in (-side, 0.0, side)])
    pos, tgt = [], []
    for z in heights.tolist():
        for x, y in zip(xs.tolist(), ys.tolist()):
            for t in targets:
                pos.append([x, y, z])
                tgt.append(t.tolist())
    return torch.tensor(pos), torch.tensor(tgt)


def spread_order(
    position: torch.Tensor, target: torch.Tensor, start: int | None = None
) -> list[int]:
    """Farthest-point order of views (positions and targets, metres), from the middle view.

    Taking views in this order covers the set evenly after a few steps; deterministic.
    """
    feats = torch.cat([position, target], dim=-1)
    n = feats.shape[0]
    first = int(((feats - feats.mean(0)).norm(dim=-1)).argmin()) if start is None else start
    order = [first]
    dist = (feats - feats[first]).norm(dim=-1)
    for _ in range(n - 1):
        nxt = int(dist.argmax())
        order.append(nxt)
        dist = torch.minimum(dist, (feats - feats[nxt]).norm(dim=-1))
    return order


class RandomViewProposer:
    """The Random-View baseline: uniform actions in [-1, 1]^6 from a seeded generator."""

    def __init__(self, seed: int):
        self.gen = torch.Generator().manual_seed(seed)

    def propose(self, batch_size: int = 1) -> torch.Tensor:
        return torch.rand(batch_size, 6, generator=self.gen) * 2 - 1


def random_views(
    shelf: ShelfGeometry, seed: int, space: ViewSpace | None = None
) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """Endless camera (position [3], target [3]) pairs of uniform random actions (seeded)."""
    space, proposer = space or ViewSpace(), RandomViewProposer(seed)
    while True:
        p, t = space.to_world(proposer.propose(), shelf)
        yield p[0], t[0]


def view_sequence(
    kind: str, shelf: ShelfGeometry, seed: int
) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """Camera (position, target) pairs: the fixed set in spread order, or random actions."""
    if kind == "fixed":
        pos, tgt = fixed_views(shelf)
        for i in spread_order(pos, tgt):
            yield pos[i], tgt[i]
    elif kind == "random":
        yield from random_views(shelf, seed)
    else:
        raise ValueError(f"views={kind!r}: allowed 'fixed', 'random'")
