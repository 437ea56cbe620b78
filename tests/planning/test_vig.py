"""Volumetric information gain on hand-made beliefs; batched vs per-ray reference."""

import pytest
import torch

from mem_maniskill.envs.config import WristCamera
from mem_maniskill.geometry.camera import look_at_pose
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.planning.vig import VIGConfig, entropy, vig, vig_reference

GRID = GridSpec.preset("coarse", (-0.4, 0.7, 0.0))
CFG = VIGConfig(camera=WristCamera(), stride=40)  # the sensor's 640 x 480


def _views(points):
    pos = torch.tensor([p for p, _ in points])
    tgt = torch.tensor([t for _, t in points])
    return look_at_pose(pos, tgt)


LEFT = ((-0.25, 0.50, 0.15), (-0.25, 0.90, 0.05))
RIGHT = ((0.25, 0.50, 0.15), (0.25, 0.90, 0.05))


def test_zero_for_a_known_map_and_largest_into_unknown_space():
    known = torch.zeros(1, *GRID.shape)
    known[0, :, 20:, :5] = 1.0
    assert float(entropy(known).max()) == 0.0
    assert torch.all(vig(known, _views([LEFT, RIGHT]), GRID, CFG) == 0)
    # Unknown on the right half only: the right view gains more.
    half = known.clone()
    half[0, 40:] = 0.5
    g = vig(half, _views([LEFT, RIGHT]), GRID, CFG)[0]
    assert float(g[1]) > 2 * float(g[0]) > 0


def test_occlusion_lowers_the_gain():
    p = torch.full((1, *GRID.shape), 0.2)
    free_gain = vig(p, _views([RIGHT]), GRID, CFG)[0, 0]
    p[0, :, 1:3, :] = 0.99  # an almost certain wall across the front
    assert float(vig(p, _views([RIGHT]), GRID, CFG)[0, 0]) < 0.7 * float(free_gain)


def test_known_voxels_are_discounted_for_the_second_view():
    p = torch.full((1, *GRID.shape), 0.3)
    poses = _views([RIGHT])
    first = vig(p, poses, GRID, CFG)[0, 0]
    from mem_maniskill.planning.vig import visibility

    seen = visibility(p[0], poses, GRID, CFG)
    again = vig(p, poses, GRID, CFG, known=seen)[0, 0]
    assert float(again) < 0.5 * float(first)


def test_batched_matches_reference_and_batches_over_maps():
    torch.manual_seed(0)
    p = torch.rand(2, *GRID.shape) * 0.6
    poses = _views([LEFT, RIGHT, ((0.0, 0.45, 0.25), (0.1, 0.95, 0.0))])
    g = vig(p, poses, GRID, CFG)
    assert g.shape == (2, 3)
    ref = vig_reference(p[1], poses, GRID, CFG)
    assert torch.allclose(g[1], ref, rtol=1e-4, atol=1e-3)


def test_views_of_the_fixed_set_look_into_the_shelf():
    from mem_maniskill.geometry.views import fixed_views

    pos, tgt = fixed_views(ShelfGeometry())
    g = vig(torch.full((1, *GRID.shape), 0.5), look_at_pose(pos[::60], tgt[::60]), GRID, CFG)
    assert bool((g > 0).all())


def test_walls_and_boards_are_opaque():
    p = torch.full((1, *GRID.shape), 0.5)
    through_wall = ((-0.6, 0.9, 0.1), (0.0, 0.9, 0.1))  # beside the shelf, looking at its side
    from_above = ((0.0, 0.9, 0.6), (0.0, 0.95, 0.1))  # above the top board, looking down
    front = ((0.0, 0.45, 0.1), (0.0, 0.9, 0.1))
    g = vig(p, _views([through_wall, from_above, front]), GRID, CFG)[0]
    assert float(g[0]) == 0.0 and float(g[1]) == 0.0 and float(g[2]) > 0


def test_view_gains_of_a_batch_match_the_dense_path_map_by_map():
    from mem_maniskill.geometry.views import fixed_views
    from mem_maniskill.planning.vig import ViewGains, dense_vig, visibility

    torch.manual_seed(1)
    pos, tgt = fixed_views(ShelfGeometry())
    poses = look_at_pose(pos[::7], tgt[::7])
    cfg = VIGConfig(stride=24)
    p = torch.rand(3, *GRID.shape) ** 2
    p[1, :, 10:14, :12] = 0.97  # a wall of objects: occlusion
    gains = ViewGains(poses, GRID, cfg)
    g = gains(p)
    assert g.shape == (3, len(poses)) and float(g.min()) >= 0 and float(g.max()) > 10
    for b in range(3):
        assert torch.allclose(g[b], dense_vig(p[b], poses, GRID, cfg), rtol=1e-5, atol=1e-3)
    assert float((g[0] - g[1]).abs().max()) > 1.0  # the wall changes the gains
    # Reused for another batch, with voxels known from the first view: as cast anew.
    known = visibility(p[0], poses[:1], GRID, cfg).expand(2, -1, -1, -1)
    again = gains(p[:2], known=known)
    assert torch.allclose(again, vig(p[:2], poses, GRID, cfg, known=known), rtol=1e-5)
    assert bool((again <= g[:2] + 1e-3).all()) and float((g[:2] - again).max()) > 1.0
    with pytest.raises(ValueError, match="p_occ"):
        gains(p[0])


def test_information_weight_falls_with_evidence_where_entropy_does_not():
    from mem_maniskill.planning.vig import voxel_information

    prior = voxel_information(torch.ones(1), torch.ones(1))
    assert float(prior) == pytest.approx(torch.log(torch.tensor(2.0)).item() - 0.5, abs=1e-5)
    evidence = torch.tensor([2.0, 10.0, 50.0, 250.0])
    info = voxel_information(0.2 * evidence, 0.8 * evidence)  # mean 0.2 throughout
    assert torch.all(info[1:] < info[:-1])
    assert float(info[-1]) == pytest.approx(1 / (2 * 250.0), rel=0.2)
    assert float(entropy(torch.tensor(0.2))) > 100 * float(info[-1])


def test_information_vig_prefers_the_unseen_side_over_confident_ambiguity():
    """Left half: p = 0.4 with much evidence (seen, ambiguous); right half: the prior (unseen).
    Entropy VIG cannot tell them apart, the information VIG looks at the unseen side."""
    from mem_maniskill.mapping.belief import Belief
    from mem_maniskill.planning.vig import gain_inputs

    alpha = torch.ones(1, *GRID.shape)
    beta = torch.ones(1, *GRID.shape)
    alpha[0, :40], beta[0, :40] = 40.0, 60.0
    belief = Belief(alpha, beta, torch.ones(1, 3, *GRID.shape[:2]))
    poses = _views([LEFT, RIGHT])
    p, h = gain_inputs(belief, "entropy")
    by_entropy = vig(p, poses, GRID, CFG, weight=h)[0]
    assert float(by_entropy[0]) > 0.8 * float(by_entropy[1])
    p, w = gain_inputs(belief, "information")
    by_info = vig(p, poses, GRID, CFG, weight=w)[0]
    assert float(by_info[1]) > 3 * float(by_info[0])
    with pytest.raises(ValueError, match="weight='bald'"):
        gain_inputs(belief, "bald")
