"""The push rolled out on the map's own objects: the map's instances as boxes, real SAPIEN
physics with the shelf and the gripper body, the pushed object's cells carried along."""

import math

import pytest
import sapien
import torch
from truth import exact_belief

from mem_maniskill.envs.catalogue import object_class
from mem_maniskill.envs.config import ShelfTaskConfig
from mem_maniskill.envs.rollout import (
    PushRollout,
    RolloutOutcome,
    _Scene,
    class_shape,
    rollout_ensemble,
    rollout_falls,
    rollout_motions,
    rollout_post_push_belief,
)
from mem_maniskill.geometry.push import PushConfig, swept_volume, tool_corners
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import BOX, Primitives, ground_truth
from mem_maniskill.mapping.topdown import instance_boxes

TASK = ShelfTaskConfig()
PUSH = PushConfig()
GRID = GridSpec.preset("coarse", TASK.shelf.interior_min)  # 1 cm cells on the board


def _boxes(centres: list[tuple[float, float, float]], size=(0.06, 0.04, 0.08)) -> Primitives:
    """Upright boxes at (x, y, yaw), labels 3, 5, 7, ..., one object each, on the board."""
    pose = torch.eye(4).repeat(len(centres), 1, 1)
    for i, (x, y, yaw) in enumerate(centres):
        c, s = math.cos(yaw), math.sin(yaw)
        pose[i, :2, :2] = torch.tensor([[c, -s], [s, c]])
        pose[i, :3, 3] = torch.tensor([x, y, TASK.shelf.board_z + size[2] / 2])
    n = len(centres)
    return Primitives(
        torch.full((n,), BOX),
        pose,
        torch.tensor([size] * n),
        torch.arange(3, 3 + 2 * n, 2),
        torch.arange(1, n + 1),
    )


def _centre_shift(boxes: Primitives, motions: torch.Tensor) -> torch.Tensor:
    """[N, 3] how far each box's centre moves under its motion."""
    m = motions[boxes.instance].double()
    c = boxes.pose[:, :3, 3].double()
    return ((m[:, :3, :3] @ c[..., None])[..., 0] + m[:, :3, 3] - c).float()


def test_the_maps_objects_become_boxes_of_their_place_size_and_label():
    truth = _boxes([(-0.1, 0.85, 0.0), (0.15, 0.9, math.radians(30))])
    boxes = instance_boxes(exact_belief(truth, GRID), GRID)
    assert boxes.label.tolist() == [3, 5] and boxes.instance.tolist() == [1, 2]
    assert torch.allclose(boxes.pose[:, :2, 3], truth.pose[:, :2, 3], atol=0.006)
    # The first spans its columns: 6 x 4 cm (+ a cell), 8 cm tall.
    long_, short = boxes.size[0, :2].max(), boxes.size[0, :2].min()
    assert long_ == pytest.approx(0.07, abs=0.011) and short == pytest.approx(0.05, abs=0.011)
    assert boxes.size[:, 2].tolist() == pytest.approx([0.08, 0.08], abs=0.011)
    yaw = math.degrees(math.atan2(boxes.pose[1, 1, 0], boxes.pose[1, 0, 0])) % 180
    assert min(abs(yaw - 30), abs(yaw - 210)) < 8  # along the second one's long side


def test_a_push_moves_the_pushed_object_along_the_stroke_and_leaves_the_rest():
    """A squat box (it slides rather than tips) in front of the stroke, another out of reach."""
    boxes = _boxes([(0.0, 0.85, 0.0), (0.25, 0.98, 0.0)], size=(0.06, 0.06, 0.05))
    swept = swept_volume((0.0, 0.80), (0.0, 0.90), math.pi / 2, 0, PUSH, TASK.shelf)
    path = tool_corners(swept.start, swept.end, swept.heading, PUSH, TASK.shelf)
    assert path[0, 1] < TASK.shelf.front_y and path[-1, 1] < TASK.shelf.front_y  # in and out
    motions = rollout_motions(boxes, swept, TASK, PUSH)
    shift = _centre_shift(boxes, motions)
    # The tip ends at 0.91, so the box's back face (at 0.82 before) reaches about there.
    assert 0.05 < float(shift[0, 1]) < 0.10 and abs(float(shift[0, 0])) < 0.02
    assert float(shift[1].norm()) < 0.002 and torch.allclose(motions[0], torch.eye(4))

    outcome = rollout_ensemble(boxes, swept, TASK, PUSH)
    assert float(outcome.spread[0]) < PushRollout().agree  # the members agree on it
    assert not rollout_falls(boxes, swept, TASK, PUSH).any()

    before = exact_belief(boxes, GRID)
    after = rollout_post_push_belief(before, GRID, swept, TASK, PUSH)
    labels = after.semantic_map()[0]
    i = int((0.0 - GRID.origin[0]) / GRID.voxel_size)
    ahead = int((0.85 + float(shift[0, 1]) - GRID.origin[1]) / GRID.voxel_size)
    behind = int((0.825 - GRID.origin[1]) / GRID.voxel_size)
    assert labels[i, ahead] == 3 and labels[i, behind] == 0  # the box's cells went with it
    far = ground_truth(_boxes([(0.25, 0.98, 0.0)], size=(0.06, 0.06, 0.05)), GRID).occupancy
    assert torch.equal(after.alpha[0][far], before.alpha[0][far])  # the other one: as it was


def test_a_tall_narrow_object_pushed_low_tips_over_in_the_rollout():
    boxes = _boxes([(0.0, 0.85, 0.0)], size=(0.04, 0.03, 0.16))
    swept = swept_volume((0.0, 0.80), (0.0, 0.92), math.pi / 2, 0, PUSH, TASK.shelf)
    assert rollout_falls(boxes, swept, TASK, PUSH).tolist() == [True]


def test_the_veto_counts_an_object_brought_to_the_front_edge_as_falling():
    """A squat box in the front row and one further in, both pushed sideways: the one that
    moves along the lip falls for the veto with a margin, the other one does not."""
    swept = swept_volume((0.12, 0.735), (0.02, 0.735), math.pi / 2, 0, PUSH, TASK.shelf)
    front, inside = (_boxes([(0.0, y, 0.0)], size=(0.06, 0.05, 0.05)) for y in (0.735, 0.85))
    assert float(_centre_shift(front, rollout_motions(front, swept, TASK, PUSH))[0].norm()) > 0.02
    margin, none = PushRollout(veto_margin=0.04), PushRollout(veto_margin=0.0)
    assert rollout_falls(front, swept, TASK, PUSH, margin).tolist() == [True]
    assert rollout_falls(front, swept, TASK, PUSH, none).tolist() == [False]
    deeper = swept_volume((0.12, 0.85), (0.02, 0.85), math.pi / 2, 0, PUSH, TASK.shelf)
    assert rollout_falls(inside, deeper, TASK, PUSH, margin).tolist() == [False]
    # Checking more members can only add to the nominal rollout's verdict.
    more = PushRollout(veto_margin=0.04, veto_members=4)
    assert rollout_falls(front, swept, TASK, PUSH, more).tolist() == [True]


def test_class_shapes_are_the_catalogue_shapes_scaled_to_the_map_box():
    soup = object_class("tomato_soup_can")  # 6.6 cm across, 10.1 cm tall
    (can,) = class_shape(soup.label, torch.tensor([0.0859, 0.076, 0.2]), TASK, 0.01).parts
    # x scaled 1.15, y 1.0: a cylinder stays round (their geometric mean); the height is
    # clipped to the task's largest height scale (1.0).
    assert can.kind == "cylinder" and can.size[2] == pytest.approx(0.101)
    assert can.size[0] == pytest.approx(0.066 * math.sqrt(1.15), abs=1e-4)
    (clipped,) = class_shape(soup.label, torch.tensor([0.5, 0.5, 0.01]), TASK, 0.01).parts
    assert clipped.size == pytest.approx((0.066 * 1.2, 0.066 * 1.2, 0.101 * 0.9))
    mustard = class_shape(
        object_class("mustard_bottle").label, torch.tensor([0.105, 0.068, 0.19]), TASK, 0.01
    )
    assert [p.kind for p in mustard.parts] == ["box", "cylinder"]  # body and neck
    assert mustard.parts[0].size[:2] == pytest.approx((0.095, 0.058))


def test_class_shaped_objects_are_simulated_as_their_catalogue_shapes():
    """A soup can the map draws as a box: with `shapes="class"` it is a can on the board (the
    task's collision shape of one), and the stroke in front of it carries it along."""
    boxes = _boxes([(0.0, 0.85, 0.0)], size=(0.076, 0.076, 0.101))
    boxes.label[:] = object_class("tomato_soup_can").label
    cfg = PushRollout(shapes="class")
    sim = _Scene(TASK, boxes, cfg)
    body = sim.objects[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    (shape,) = body.collision_shapes  # the task's can: a prism of the can's radius
    assert isinstance(shape, sapien.physx.PhysxCollisionShapeConvexMesh)
    assert shape.scale.tolist() == pytest.approx([0.033, 0.033, 0.0505], abs=1e-4)
    sim.run(0.3)
    assert float(sim.poses()[0, 2, 3]) == pytest.approx(TASK.shelf.board_z, abs=0.002)  # on it

    swept = swept_volume((0.0, 0.80), (0.0, 0.90), math.pi / 2, 0, PUSH, TASK.shelf)
    motions = rollout_motions(boxes, swept, TASK, PUSH, cfg)
    shift = _centre_shift(boxes, motions)
    assert 0.04 < float(shift[0, 1]) < 0.11 and abs(float(shift[0, 0])) < 0.03
    assert float(motions[1, 2, 2]) > 0.99  # it stays upright
    assert not rollout_falls(boxes, swept, TASK, PUSH, cfg).any()


def test_only_objects_that_move_and_on_whose_place_the_members_agree_are_carried():
    boxes = _boxes([(-0.2, 0.8, 0.0), (0.0, 0.8, 0.0), (0.2, 0.8, 0.0)])
    motions = torch.eye(4).repeat(4, 1, 1)
    motions[1:, 1, 3] = 0.05  # all three move 5 cm ...
    outcome = RolloutOutcome(
        boxes, motions, torch.tensor([0.05, 0.05, 0.002]), torch.tensor([0.01, 0.05, 0.0])
    )
    cfg = PushRollout(agree=0.02, min_shift=0.005)
    # ... the first moves and the members agree, they disagree on the second, the third
    # barely moves.
    assert outcome.agreed(cfg).tolist() == [True, False, False]
    assert outcome.disputed(cfg).tolist() == [False, True, False]
    kept = outcome.motions_of(outcome.agreed(cfg))
    assert torch.equal(kept[1], motions[1]) and torch.equal(kept[2], torch.eye(4))
    assert torch.equal(kept[3], torch.eye(4)) and torch.equal(kept[0], torch.eye(4))


def test_boxes_drawn_overlapping_part_without_counting_as_pushed():
    """Two boxes the map draws overlapping, far from the stroke: they part as they settle,
    the same in the rollout and with the tool held outside, so neither counts as moved."""
    boxes = _boxes([(-0.25, 0.95, 0.0), (-0.22, 0.95, 0.0), (0.1, 0.85, 0.0)])
    swept = swept_volume((0.1, 0.80), (0.1, 0.88), math.pi / 2, 0, PUSH, TASK.shelf)
    shift = _centre_shift(boxes, rollout_motions(boxes, swept, TASK, PUSH, PushRollout(shrink=0)))
    assert shift[:2].norm(dim=-1).max() < 0.002 and float(shift[2, 1]) > 0.02


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("shrink", 0.05),
        ("soften", 1.5),
        ("settle_s", -1.0),
        ("min_cells", 0),
        ("sim_freq", 5),
        ("members", 0),
        ("agree", 0.0),
        ("veto_margin", -0.01),
        ("veto_members", 5),
        ("shapes", "mesh"),
        ("class_fat", -0.01),
    ],
)
def test_bad_settings_name_the_field(field, value):
    shown = repr(value) if isinstance(value, str) else value
    with pytest.raises(ValueError, match=f"post_push_rollout.{field}={shown}"):
        PushRollout(**{field: value}).validate()
