"""Grid transforms, ground-truth rasterisation, belief statistics and files, metrics."""

import math

import pytest
import torch

from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import (
    BOX,
    CYLINDER,
    Primitives,
    ground_truth,
    load_ground_truth,
)
from mem_maniskill.mapping.metrics import ece, miou

GRID = GridSpec.preset("paper", (-0.4, 0.7, 0.0))


def test_presets_and_index_round_trip():
    assert GRID.shape == (160, 80, 52) and GRID.voxel_size == 0.005
    assert GridSpec.preset("coarse", (0, 0, 0)).shape == (80, 40, 26)
    pts = torch.tensor([[-0.4 + 1e-4, 0.7 + 1e-4, 1e-4], [0.3999, 1.0999, 0.2599], [0.5, 0.8, 0.1]])
    idx, inside = GRID.world_to_index(pts)
    assert inside.tolist() == [True, True, False]
    assert idx[0].tolist() == [0, 0, 0] and idx[1].tolist() == [159, 79, 51]
    back = GRID.index_to_world(idx[:2])
    assert torch.allclose(back, pts[:2], atol=GRID.voxel_size)
    with pytest.raises(ValueError, match="grid preset"):
        GridSpec.preset("fine", (0, 0, 0))
    with pytest.raises(ValueError, match="voxel_size"):
        GridSpec((0, 0, 0), float("nan"), (1, 1, 1))


def _prims(kinds, centers, sizes, yaws, labels):
    poses = []
    for c, yaw in zip(centers, yaws):
        p = torch.eye(4)
        p[:2, :2] = torch.tensor([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        p[:3, 3] = torch.tensor(c)
        poses.append(p)
    n = len(kinds)
    return Primitives(
        torch.tensor(kinds),
        torch.stack(poses),
        torch.tensor(sizes),
        torch.tensor(labels),
        torch.arange(1, n + 1),
    )


def test_ground_truth_volumes_and_top_down_labels():
    prims = _prims(
        [BOX, CYLINDER, BOX],
        [(0.0, 0.9, 0.05), (0.2, 0.9, 0.07), (0.0, 0.9, 0.125)],
        [(0.10, 0.06, 0.10), (0.08, 0.08, 0.14), (0.04, 0.04, 0.05)],
        [0.3, 0.0, 0.0],
        [1, 7, 3],
    )
    gt = ground_truth(prims, GRID)
    v = GRID.voxel_size**3
    box_vol = 0.10 * 0.06 * 0.10 + 0.04 * 0.04 * 0.05
    cyl_vol = math.pi * 0.04**2 * 0.14
    assert gt.occupancy.sum() * v == pytest.approx(box_vol + cyl_vol, rel=0.06)
    # The small box stands on top of the big one: seen from above, its label wins there.
    ix = int((0.0 + 0.4) / 0.005)
    iy = int((0.9 - 0.7) / 0.005)
    assert int(gt.semantics[ix, iy]) == 3
    assert int(gt.semantics[ix + 8, iy]) == 1
    assert int(gt.semantics[int(0.6 / 0.005), iy]) == 7
    assert int(gt.semantics[0, 0]) == 0


def test_belief_statistics_and_npz_round_trip(tmp_path):
    b = Belief.prior(GridSpec.preset("coarse", (0, 0, 0)), 15)
    assert float(b.occupancy_uncertainty().max()) == pytest.approx(1 / 12)
    assert float(b.semantic_uncertainty().max()) == pytest.approx(1.0)
    b.alpha[0, 0, 0, 0] = 9.0
    b.lam[0, 4, 0, 0] = 86.0
    assert float(b.occupancy_prob()[0, 0, 0, 0]) == pytest.approx(0.9)
    assert int(b.semantic_map()[0, 0, 0]) == 4
    assert float(b.semantic_uncertainty()[0, 0, 0]) == pytest.approx(15 / 100)
    grid = GridSpec.preset("coarse", (0, 0, 0))
    b.save_npz(tmp_path / "b.npz", grid)
    b2, g2 = Belief.load_npz(tmp_path / "b.npz")
    assert g2 == grid and torch.equal(b2.alpha, b.alpha) and torch.equal(b2.lam, b.lam)
    (tmp_path / "bad.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="belief"):
        Belief.load_npz(tmp_path / "bad.npz")


def test_forgotten_columns_return_to_the_prior_and_the_rest_is_kept():
    grid = GridSpec.preset("coarse", (0, 0, 0))
    b = Belief.prior(grid, 15)
    b.alpha[:] = 9.0
    b.lam[:, 4] = 86.0
    mask = torch.zeros(1, *grid.shape[:2], dtype=torch.bool)
    mask[0, 10:20, 5:8] = True
    f = b.with_columns_forgotten(mask)
    assert torch.equal(f.alpha[0, 10:20, 5:8], torch.ones(10, 3, grid.shape[2]))
    assert torch.equal(f.lam[0, :, 10:20, 5:8], torch.ones(15, 10, 3))
    assert float(f.semantic_uncertainty()[0, 12, 6]) == pytest.approx(1.0)
    keep = ~mask[0]
    assert torch.equal(f.alpha[0][keep], b.alpha[0][keep])
    assert torch.equal(f.lam[0][:, keep], b.lam[0][:, keep])
    assert float(b.alpha[0, 12, 6, 0]) == 9.0  # a new belief, the old one untouched


def test_ground_truth_file(tmp_path):
    prims = _prims([BOX], [(0.0, 0.9, 0.05)], [(0.1, 0.1, 0.1)], [0.0], [2])
    gt = ground_truth(prims, GRID)
    gt.save_npz(tmp_path / "gt.npz", GRID)
    gt2, g2 = load_ground_truth(tmp_path / "gt.npz")
    assert g2 == GRID and torch.equal(gt2.occupancy, gt.occupancy)


def test_miou_and_ece_on_hand_made_cases():
    t = torch.tensor([0, 0, 1, 1, 2, 2])
    assert miou(t, t, 3) == pytest.approx(1.0)
    p = torch.tensor([0, 0, 1, 0, 2, 2])
    # class 0: I=2 U=3; class 1: I=1 U=2; class 2: I=2 U=2
    assert miou(p, t, 3) == pytest.approx((2 / 3 + 1 / 2 + 1) / 3)
    conf = torch.tensor([0.95, 0.95, 0.95, 0.95])
    assert ece(conf, torch.tensor([True, True, True, True])) == pytest.approx(0.05)
    assert ece(conf, torch.tensor([False, False, False, False])) == pytest.approx(0.95)
    with pytest.raises(ValueError, match="shape"):
        miou(p, t[:3], 3)


def test_gt_class_miou_ignores_a_stray_class_but_counts_its_cells():
    t = torch.tensor([0] * 8 + [1] * 4)
    p = t.clone()
    p[0] = 2  # one background cell labelled with a class the scene does not contain
    # present classes: 0 (I=7, U=8), 1 (1.0), 2 (I=0, U=1) -> the stray cell costs a third
    assert miou(p, t, 3) == pytest.approx((7 / 8 + 1 + 0) / 3)
    # ground-truth classes: the stray cell is still a miss of class 0
    assert miou(p, t, 3, "target") == pytest.approx((7 / 8 + 1) / 2)
    assert miou(t, t, 3, "target") == pytest.approx(1.0)
    with pytest.raises(ValueError, match="classes='all'"):
        miou(p, t, 3, "all")
