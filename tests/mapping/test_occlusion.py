"""The occlusion measure on a hand-made ground truth: a full-height wall hides what stands
behind it from every fixed view."""

import pytest
import torch

from mem_maniskill.geometry.camera import look_at_pose
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.geometry.views import fixed_views
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import GroundTruth
from mem_maniskill.mapping.occlusion import (
    hidden_cells,
    hidden_fraction,
    hidden_object_count,
    hidden_share,
)
from mem_maniskill.planning.vig import VIGConfig, visibility


def _scene(grid: GridSpec, wall: bool) -> GroundTruth:
    """A 4 x 4 cell box (object 2) in the middle of the board, behind a wall (object 1) across
    the whole width and height of the compartment, one cell thick, near its front."""
    x, y, _ = grid.shape
    occ = torch.zeros(grid.shape, dtype=torch.bool)
    sem = torch.zeros((x, y), dtype=torch.long)
    ins = torch.zeros((x, y), dtype=torch.long)
    occ[x // 2 - 2 : x // 2 + 2, 25:29, :5] = True
    sem[x // 2 - 2 : x // 2 + 2, 25:29] = 5
    ins[x // 2 - 2 : x // 2 + 2, 25:29] = 2
    if wall:
        occ[:, 4, :] = True
        sem[:, 4] = 3
        ins[:, 4] = 1
    return GroundTruth(occ, sem, ins)


@pytest.mark.parametrize("wall", [False, True])
def test_a_wall_hides_the_box_behind_it(wall):
    shelf = ShelfGeometry()
    grid = GridSpec.preset("coarse", shelf.interior_min)
    poses = look_at_pose(*fixed_views(shelf))[::5]
    cfg = VIGConfig(stride=16)

    def cast(occ, p):
        return visibility(occ, p, grid, cfg)

    gt = _scene(grid, wall)
    hidden = hidden_cells(gt, poses, cast)
    box = gt.instances == 2
    if wall:
        assert torch.equal(hidden, box)  # the wall is seen, all of the box is hidden
        assert hidden_object_count(gt, hidden) == 1
        share = box.sum().item() / (gt.semantics > 0).sum().item()
        assert hidden_share(gt.semantics, hidden) == pytest.approx(share)
        assert hidden_fraction(gt, poses, cast) == pytest.approx(share)
        # stop_below=1: the cast may stop once no object is unseen: never here
        assert torch.equal(hidden_cells(gt, poses, cast, stop_below=1), box)
    else:
        # in the open the box is seen (its front face at least; sparse rays miss some columns)
        assert hidden_object_count(gt, hidden) == 0 and hidden.sum() < box.sum() / 2
        assert (hidden <= box).all()
