"""Occlusion of a scene: the object cells that no view of a view set sees.

Measured on the ground truth: a top-down cell (x, y) is seen when some occupied voxel of its
column has visibility > 0.5 from at least one view, the visibility ray-cast through the true
occupancy by the caller's `cast` (e.g. `planning.vig.visibility` at a fixed resolution);
an object cell no view sees is hidden. Simulator-free: the scene comes in as a `GroundTruth`,
the views as camera poses.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from mem_maniskill.mapping.ground_truth import GroundTruth

Cast = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""(occupancy [X, Y, Z] float, camera poses [V, 4, 4]) -> visibility [V, X, Y, Z]."""

VIEW_GROUP = 20
"""Views cast at once between early-stop checks."""
SPREAD = 97
"""Views are cast in the order k * 97 mod V (coprime to the fixed set's 300): each group
spreads over the set, so an early stop has seen the scene from all around."""


def hidden_cells(
    gt: GroundTruth, poses: torch.Tensor, cast: Cast, stop_below: int = 0
) -> torch.Tensor:
    """[X, Y] bool: object cells of `gt` of whose column no view in `poses` sees a voxel.

    The views are cast in groups, in an order that spreads each group over the set; the cast
    stops early once fewer than `stop_below` objects are still unseen (more views only see
    more), else it covers every view."""
    order = (torch.arange(len(poses)) * SPREAD) % len(poses)
    seen = torch.zeros(gt.semantics.shape, dtype=torch.bool, device=gt.semantics.device)
    hidden = gt.semantics > 0
    for group in order.split(VIEW_GROUP):
        vis = cast(gt.occupancy.float(), poses[group]).amax(dim=0)
        seen |= ((vis > 0.5) & gt.occupancy).any(dim=-1)
        hidden = (gt.semantics > 0) & ~seen
        if stop_below and hidden_object_count(gt, hidden) < stop_below:
            break
    return hidden


def hidden_share(semantics: torch.Tensor, hidden: torch.Tensor) -> float:
    """The fraction of top-down object cells that are hidden."""
    return float(hidden.sum() / (semantics > 0).sum().clamp(min=1))


def hidden_fraction(gt: GroundTruth, poses: torch.Tensor, cast: Cast) -> float:
    """Occlusion of a scene: `hidden_share` of its `hidden_cells` over every view."""
    return hidden_share(gt.semantics, hidden_cells(gt, poses, cast))


def hidden_object_count(gt: GroundTruth, hidden: torch.Tensor) -> int:
    """Objects with top-down cells of which none is seen (an object with no cell on the grid
    is not counted)."""
    ids = gt.instances[gt.instances > 0]
    seen = gt.instances[(gt.instances > 0) & ~hidden]
    return len(set(ids.unique().tolist()) - set(seen.unique().tolist()))
