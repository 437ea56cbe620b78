"""The map across a push on hand-made beliefs and objects: the gated prediction keeps the
pre-push belief where the push changes nothing; the true motions carry each object's cells."""

import math

import pytest
import torch
from truth import exact_belief

from mem_maniskill.mapping.fusion import Evidence
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import BOX, Primitives, ground_truth
from mem_maniskill.mapping.post_push import (
    PostPushGate,
    PostPushTrack,
    affected_columns,
    gated_belief,
    moved_instances,
    object_motions,
    tracked_belief,
    true_motion_belief,
)
from mem_maniskill.mapping.push_prior import rigid_push
from mem_maniskill.mapping.swept import SweptVolume, swept_cells

GRID = GridSpec.preset("coarse", (-0.4, 0.7, 0.0))  # 1 cm cells, x -0.4..0.4, y 0.7..1.1


def _pose(x: float, y: float, yaw: float = 0.0, z: float = 0.04) -> torch.Tensor:
    t = torch.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    t[:2, :2] = torch.tensor([[c, -s], [s, c]])
    t[:3, 3] = torch.tensor([x, y, z])
    return t


def _boxes(poses: list[torch.Tensor]) -> Primitives:
    """Boxes of 6 x 4 x 8 cm, labels 3, 5, 7, ..., one object each."""
    n = len(poses)
    return Primitives(
        torch.full((n,), BOX),
        torch.stack(poses),
        torch.tensor([[0.06, 0.04, 0.08]] * n),
        torch.arange(3, 3 + 2 * n, 2),
        torch.arange(1, n + 1),
    )


def test_true_motions_carry_the_moved_object_and_keep_the_other_exactly():
    before = _boxes([_pose(0.0, 0.8), _pose(0.2, 0.8)])
    after = _boxes([_pose(0.0, 0.9, math.pi / 2), _pose(0.2, 0.8)])  # A: +10 cm and turned
    motions = object_motions(before, after)
    assert torch.allclose(motions[2], torch.eye(4), atol=1e-6)
    assert moved_instances(before, motions, GRID.voxel_size / 2) == [1]
    pre = exact_belief(before, GRID)
    out = true_motion_belief(pre, GRID, before, motions)
    truth = ground_truth(after, GRID)
    assert torch.equal(out.occupancy_map()[0], truth.occupancy)  # exactly where it is now
    assert torch.equal(out.semantic_map()[0], truth.semantics)
    b_cells = ground_truth(_boxes([_pose(0.2, 0.8)]), GRID).occupancy
    assert torch.equal(out.alpha[0][b_cells], pre.alpha[0][b_cells])
    assert torch.equal(out.lam[0][:, b_cells.any(-1)], pre.lam[0][:, b_cells.any(-1)])
    # A's old cells that it no longer covers are the free template: free background.
    left = ground_truth(_boxes([_pose(0.0, 0.8)]), GRID).occupancy & ~truth.occupancy
    assert left.any() and not out.occupancy_map()[0][left].any()
    assert torch.equal(pre.alpha, exact_belief(before, GRID).alpha)  # the input is not modified


def test_nothing_moved_is_the_belief_itself_and_mismatched_parts_are_an_error():
    before = _boxes([_pose(0.0, 0.8)])
    pre = exact_belief(before, GRID)
    out = true_motion_belief(pre, GRID, before, object_motions(before, before))
    assert torch.equal(out.alpha, pre.alpha) and torch.equal(out.lam, pre.lam)
    with pytest.raises(ValueError, match="same order"):
        object_motions(before, _boxes([_pose(0.0, 0.8), _pose(0.2, 0.8)]))


def _push() -> SweptVolume:
    return SweptVolume.band((0.03, 0.72), (0.03, 0.82), 0.09, (0.0075, 0.0725))


def test_gated_belief_keeps_the_pre_push_belief_outside_the_affected_region():
    pre = exact_belief(_boxes([_pose(0.03, 0.775), _pose(0.25, 0.8)]), GRID)
    rigid = rigid_push(pre, _push(), GRID)
    cells = swept_cells(_push(), GRID)[None]
    region = affected_columns(pre, rigid, cells, margin=2)
    moved = (rigid.alpha != pre.alpha).any(-1)
    assert (region >= cells).all() and (region >= moved).all()
    assert region.sum() > (cells | moved).sum()  # grown by the margin
    far = ground_truth(_boxes([_pose(0.25, 0.8)]), GRID).occupancy.any(-1)[None]
    assert not (region & far).any()
    # A prediction that also changes the far box (as a network may): only the region counts.
    predicted = rigid.clone()
    predicted.alpha[0][far[0]] += 5.0
    predicted.lam[0][:, far[0]] += 5.0
    sure = torch.ones(1, *GRID.shape[:2])
    out = gated_belief(pre, predicted, sure, region, PostPushGate(soften=0.0))
    inside = region[..., None].expand_as(pre.alpha)
    assert torch.equal(out.alpha[~inside], pre.alpha[~inside])  # far box, free space: as before
    assert torch.equal(out.lam[0][:, ~region[0]], pre.lam[0][:, ~region[0]])
    assert torch.allclose(out.alpha[inside], rigid.alpha[inside])  # P(changed) = 1: the prediction
    unsure = torch.zeros(1, *GRID.shape[:2])
    kept = gated_belief(pre, rigid, unsure, region, PostPushGate())
    assert torch.allclose(kept.alpha, pre.alpha) and torch.allclose(kept.lam, pre.lam)


def test_softening_lowers_the_evidence_where_the_outcome_is_uncertain_not_the_labels():
    pre = exact_belief(_boxes([_pose(0.03, 0.775)]), GRID)
    rigid = rigid_push(pre, _push(), GRID)
    region = affected_columns(pre, rigid, swept_cells(_push(), GRID)[None], 2)
    half = torch.full((1, *GRID.shape[:2]), 0.5)
    hard = gated_belief(pre, rigid, half, region, PostPushGate(high=0.5, soften=0.0))
    soft = gated_belief(pre, rigid, half, region, PostPushGate(high=0.5, soften=0.8))
    assert torch.equal(soft.occupancy_map(), hard.occupancy_map())
    assert torch.equal(soft.semantic_map(), hard.semantic_map())
    r = region[0]
    assert torch.allclose(soft.alpha[0][r] - 1, 0.2 * (hard.alpha[0][r] - 1), atol=1e-5)
    assert torch.equal(soft.alpha[0][~r], pre.alpha[0][~r])


def test_gate_settings_are_checked():
    with pytest.raises(ValueError, match=r"gate.low=0.6, high=0.5: need 0 <= low < high <= 1"):
        PostPushGate(low=0.6, high=0.5).validate("gate.")
    with pytest.raises(ValueError, match="post_push_gate.source='net': allowed model, rigid"):
        PostPushGate(source="net").validate()
    with pytest.raises(ValueError, match="margin=-1"):
        PostPushGate(margin=-1).validate()


def _frame(prims: Primitives, seen: torch.Tensor) -> Evidence:
    """What a frame of the scene `prims` says in the columns `seen` [X, Y]: their occupied and
    free voxels and top-down labels (nothing elsewhere)."""
    gt = ground_truth(prims, GRID)
    s3 = seen[..., None].expand_as(gt.occupancy)
    return Evidence(
        (gt.occupancy & s3)[None],
        (~gt.occupancy & s3)[None],
        torch.where(seen, gt.semantics, torch.full_like(gt.semantics, -1))[None],
    )


def test_tracking_moves_a_pushed_object_to_where_the_frame_sees_it():
    before = _boxes([_pose(0.0, 0.8), _pose(0.2, 0.8)])
    after = _boxes([_pose(0.0, 0.86), _pose(0.2, 0.8)])  # A pushed 6 cm along +y
    pre = exact_belief(before, GRID)
    near = torch.zeros(GRID.shape[:2], dtype=torch.bool)
    near[30:50, 0:30] = True  # A's columns and around: what the post-push belief forgot
    base = pre.with_columns_forgotten(near[None])
    stroke = ((0.0, 0.74), (0.0, 1.0), 0.06)
    cfg = PostPushTrack(enabled=True)
    out, report = tracked_belief(pre, base, _frame(after, near), stroke, GRID, cfg)
    truth = ground_truth(after, GRID)
    assert len(report) == 1 and report[0].tracked  # A only: B's columns did not change
    assert report[0].shift == pytest.approx((0.06, 0.0, 0.0))
    assert torch.equal(out.semantic_map()[0][near], truth.semantics[near])
    assert torch.equal(out.occupancy_map()[0][near], truth.occupancy[near])
    assert torch.equal(out.alpha[0][~near], base.alpha[0][~near])  # elsewhere: the base map

    # Seen where it stood: its pre-push columns come back.
    out, report = tracked_belief(pre, base, _frame(before, near), stroke, GRID, cfg)
    assert report[0].tracked and report[0].shift == (0.0, 0.0, 0.0)
    a_cells = pre.semantic_map()[0] == 3
    assert torch.equal(out.alpha[0][a_cells], pre.alpha[0][a_cells])
    # Not seen at all: the base map stays.
    unseen = torch.zeros_like(near)
    out, report = tracked_belief(pre, base, _frame(after, unseen), stroke, GRID, cfg)
    assert not report[0].tracked and torch.equal(out.alpha, base.alpha)


def test_track_settings_are_checked():
    with pytest.raises(ValueError, match="yaw_deg"):
        PostPushTrack(yaw_deg=(10.0, 20.0)).validate()
    with pytest.raises(ValueError, match="lateral=-1"):
        PostPushTrack(lateral=-1).validate()
