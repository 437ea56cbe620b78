"""A push's way in and out against the map (`planning.approach`), on hand-made beliefs."""

import numpy as np
import pytest

from mem_maniskill.geometry.push import PushConfig, approach_corridors, outside_point
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.planning.approach import ApproachConfig, approach_clear
from mem_maniskill.planning.pushes import Push

GRID = GridSpec.preset("coarse", (-0.4, 0.7, 0.0))
SHELF, TOOL = ShelfGeometry(), PushConfig()
# Straight into the shelf from x = 0, starting 15 cm deep: the gripper enters along x = 0.
PUSH = Push((0.0, 0.85), (0.0, 1.0), 0.08)


def _belief(*boxes: tuple) -> Belief:
    """Everything confidently free except the given (x cells, y cells[, label]) boxes, label 3
    unless given."""
    b = Belief.prior(GRID, 15)
    b.beta[:] = 20.0
    b.lam[0, 0] = 30.0
    for xs, ys, *label in boxes:
        b.alpha[0, xs, ys, :8], b.beta[0, xs, ys, :8] = 50.0, 1.0
        b.lam[0, :, xs, ys] = 1.0
        b.lam[0, label[0] if label else 3, xs, ys] = 30.0
    return b


def test_corridors_run_from_in_front_of_the_shelf_to_the_stroke():
    entry, leave = approach_corridors(PUSH.start, PUSH.end, np.pi / 2, 0, TOOL, SHELF)
    pre = outside_point(PUSH.start, np.pi / 2, TOOL, SHELF)
    assert pre == pytest.approx([0.0, SHELF.front_y - TOOL.approach_offset])
    assert entry[:, 1].min() == pytest.approx(pre[1] - TOOL.tool_back)
    assert entry[:, 1].max() == pytest.approx(PUSH.start[1] + TOOL.tool_ahead)
    assert entry[:, 0].min() == pytest.approx(-TOOL.tool_width / 2)
    back = PUSH.end[1] - TOOL.back_off  # the way out starts where the tool backed off to
    assert leave[:, 1].max() == pytest.approx(back + TOOL.tool_ahead)


def test_an_object_on_the_way_in_blocks_the_push_and_the_pushed_one_does_not():
    cfg = ApproachConfig(check=True)
    # x cells 38-42 are x in [-0.02, 0.03]: on the way in (y 0.75-0.79) and in the stroke.
    on_the_way = _belief((slice(38, 43), slice(5, 9)))
    pushed = _belief((slice(38, 43), slice(17, 22)))
    beside = _belief((slice(60, 66), slice(5, 9)))
    for belief, clear in ((on_the_way, False), (pushed, True), (beside, True)):
        assert approach_clear(belief, GRID, [PUSH], TOOL, SHELF, cfg) == [clear]
    off = ApproachConfig(check=False)
    assert approach_clear(on_the_way, GRID, [PUSH, PUSH], TOOL, SHELF, off) == [True, True]
    # A few fuzzy cells are not an object.
    edge = _belief((slice(40, 41), slice(5, 8)))
    assert approach_clear(edge, GRID, [PUSH], TOOL, SHELF, cfg) == [True]
    tight = ApproachConfig(check=True, max_cells=2)
    assert approach_clear(edge, GRID, [PUSH], TOOL, SHELF, tight) == [False]
    assert not ApproachConfig().check  # the paper's pushes by default


def test_a_push_that_would_shove_a_neighbour_on_is_not_clear_ahead():
    cfg = ApproachConfig(clear_ahead=True)
    pushed = (slice(38, 43), slice(17, 22))  # y 0.87-0.92, carried about 6 cm along +y
    behind = _belief(pushed, (slice(38, 43), slice(25, 30), 5))
    far = _belief(pushed, (slice(38, 43), slice(34, 39), 5))
    beside = _belief(pushed, (slice(60, 66), slice(25, 30), 5))
    for belief, clear in ((behind, False), (far, True), (beside, True)):
        assert approach_clear(belief, GRID, [PUSH], TOOL, SHELF, cfg) == [clear]
    assert approach_clear(behind, GRID, [PUSH], TOOL, SHELF, ApproachConfig()) == [True]
    both = ApproachConfig(check=True, clear_ahead=True)  # the way in is clear here as well
    assert approach_clear(far, GRID, [PUSH], TOOL, SHELF, both) == [True]


def test_bad_settings_name_the_field():
    bad_ones = (
        (dict(occupied=1.0), "occupied"),
        (dict(max_cells=-1), "max_cells"),
        (dict(max_ahead_cells=-1), "max_ahead_cells"),
    )
    for bad, field in bad_ones:
        with pytest.raises(ValueError, match=field):
            ApproachConfig(**bad).validate()
