"""The shipped CNABU weights load by default, fit the coarse grid and improve the map of a
real scene over classical fusion; missing or corrupt files give clear errors."""

import pytest
import torch

from mem_maniskill.cnabu import inference
from mem_maniskill.cnabu.inference import (
    ClassicalUpdater,
    default_weights,
    load_observation_updater,
    load_push_predictor,
)
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.geometry.views import view_sequence
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import fuse
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.metrics import map_metrics
from mem_maniskill.mapping.observation import Observation
from mem_maniskill.mapping.post_push import PostPushGate
from mem_maniskill.mapping.swept import SweptVolume


def test_shipped_weights_load_and_are_small():
    for kind in ("obs", "push"):
        path = default_weights(kind)
        assert path.is_file() and path.stat().st_size < 5e6
    obs = load_observation_updater()
    push = load_push_predictor()
    assert obs.grid == push.grid == GridSpec.preset("coarse", (-0.4, 0.7, 0.0))
    # the alternative trained across pushes: the same network, other weights
    across = load_observation_updater(default_weights("obs").with_name("cnabu_obs_push.pt"))
    assert across.grid == obs.grid and across.model.cfg == obs.model.cfg
    key = next(iter(obs.model.state_dict()))
    assert not torch.equal(across.model.state_dict()[key], obs.model.state_dict()[key])


def test_rigid_base_push_weights_carry_a_box_with_the_tool():
    """cnabu_push_rigid.pt (not the default): a certain box in the tool's path ends up further
    along the push, as the rigid prediction it corrects says."""
    path = default_weights("push").with_name("cnabu_push_rigid.pt")
    assert path.stat().st_size < 5e6
    push = load_push_predictor(path)
    assert push.model.cfg.base == "rigid" and push.grid == GridSpec.preset(
        "coarse", (-0.4, 0.7, 0.0)
    )
    b = Belief.prior(push.grid, NUM_CLASSES)
    b.beta[:] = 30.0
    b.lam[:, 0] = 200.0
    # Box of class 3 at x 0.0..0.06, y 0.75..0.80 (cells 40..45, 5..9), 8 cm high.
    b.alpha[0, 40:46, 5:10, :8], b.beta[0, 40:46, 5:10, :8] = 50.0, 1.0
    b.lam[0, :, 40:46, 5:10] = 1.0
    b.lam[0, 3, 40:46, 5:10] = 200.0
    swept = SweptVolume.band((0.03, 0.72), (0.03, 0.82), 0.09, (0.0075, 0.0725))
    pred, p_changed = push.predict(b, swept)
    ys = torch.nonzero(pred.semantic_map()[0] == 3)[:, 1].float()
    assert ys.numel() > 15 and 5 <= float(ys.mean()) - 7.0 <= 8  # moved ~6.5 cm deeper
    assert float(pred.occupancy_prob()[0, 40:46, 5:9].amax(-1).max()) < 0.5  # its old cells
    assert p_changed.shape == (1, 80, 40)

    # Tempered: the same map, evidence scaled by 1 - P(changed), semantics untouched.
    honest = load_push_predictor(path, temper_occupancy=True)
    tempered, p_again = honest.predict(b, swept)
    assert torch.equal(p_again, p_changed) and torch.equal(tempered.lam, pred.lam)
    assert torch.equal(tempered.occupancy_map(), pred.occupancy_map())
    keep = (1 - p_changed)[..., None]
    assert torch.allclose(tempered.alpha - 1, (pred.alpha - 1) * keep, atol=1e-5)
    moved = p_changed[0] > 0.5
    assert moved.any()
    u, u_t = pred.occupancy_uncertainty()[0], tempered.occupancy_uncertainty()[0]
    assert float(u_t[moved].mean()) > float(u[moved].mean())  # less sure where it may have moved
    many, _ = honest.predict_pushes(b, [swept, swept])
    assert torch.allclose(many.alpha[1], tempered.alpha[0], atol=1e-5)


def test_gated_push_prediction_keeps_what_the_push_cannot_change():
    """The shipped push CNABU gated: a box far from the tool keeps its belief exactly while
    the network alone changes it; candidates in one batch get what each alone would."""
    plain = load_push_predictor()
    gated = load_push_predictor(gate=PostPushGate(margin=2, soften=0.5))
    b = Belief.prior(plain.grid, NUM_CLASSES)
    b.beta[:] = 30.0
    b.lam[:, 0] = 200.0
    for x0, label in ((40, 3), (65, 5)):  # boxes at x 0.0..0.06 (in the path) and 0.25..0.31
        b.alpha[0, x0 : x0 + 6, 5:10, :8], b.beta[0, x0 : x0 + 6, 5:10, :8] = 50.0, 1.0
        b.lam[0, :, x0 : x0 + 6, 5:10] = 1.0
        b.lam[0, label, x0 : x0 + 6, 5:10] = 200.0
    swept = SweptVolume.band((0.03, 0.72), (0.03, 0.82), 0.09, (0.0075, 0.0725))
    other = SweptVolume.band((-0.2, 0.72), (-0.2, 0.8), 0.09, (0.0075, 0.0725))
    net, _ = plain.predict(b, swept)
    out, p_changed = gated.predict(b, swept)
    far = (slice(60, 80), slice(0, 40))
    assert not torch.equal(net.alpha[0][far], b.alpha[0][far])  # the network alone changes it
    assert torch.equal(out.alpha[0][far], b.alpha[0][far])
    assert torch.equal(out.lam[0][(slice(None), *far)], b.lam[0][(slice(None), *far)])
    assert float(p_changed[0, 40:46, 5:10].mean()) > 0.5  # the pushed box: a change expected
    assert not out.alpha.is_inference() and not p_changed.is_inference()
    out.alpha += 0  # normal tensors: callers may change them in place
    many, p_many = gated.predict_pushes(b, [other, swept])
    assert torch.allclose(many.alpha[1], out.alpha[0], atol=1e-5)
    assert torch.allclose(many.lam[1], out.lam[0], atol=1e-4)
    assert torch.allclose(p_many[1], p_changed[0], atol=1e-6)
    with pytest.raises(ValueError, match="gate.*soften=2"):
        load_push_predictor(gate=PostPushGate(soften=2.0))


def test_cnabu_beats_classical_occupancy_on_a_real_scene(shelf_env):
    u = shelf_env.unwrapped
    shelf_env.reset(seed=200_005)
    cnabu = load_observation_updater()
    grid = cnabu.grid
    classical = ClassicalUpdater(grid)
    gt = u.scene_ground_truth(grid)
    beliefs = {"c": Belief.prior(grid, NUM_CLASSES), "n": Belief.prior(grid, NUM_CLASSES)}
    views = view_sequence("fixed", u.task_config.shelf, 0)
    fused = 0
    while fused < 4:
        p, t = next(views)
        if u.move_camera(p[None], t[None])[0].feasible:
            ev = fuse(Observation.from_frame(u.camera_frame()), grid)
            beliefs["c"] = classical.update(beliefs["c"], ev)
            beliefs["n"] = cnabu.update(beliefs["n"], ev)
            fused += 1
    mc, mn = map_metrics(beliefs["c"], gt), map_metrics(beliefs["n"], gt)
    assert mn["occ_miou"] > mc["occ_miou"] + 0.1
    assert mn["occ_ece"] <= mc["occ_ece"]
    assert float(beliefs["n"].alpha.min()) >= 1


def test_missing_or_corrupt_weights(monkeypatch, tmp_path):
    monkeypatch.setattr(inference, "WEIGHTS_DIR", tmp_path)
    with pytest.raises(FileNotFoundError, match="classical updater"):
        load_observation_updater()
    (tmp_path / "cnabu_push.pt").write_bytes(b"\x00" * 64)
    with pytest.raises(ValueError, match="not a readable CNABU checkpoint"):
        load_push_predictor()
    with pytest.raises(ValueError, match="kind"):
        default_weights("grasp")
    # The classical update needs no file.
    grid = GridSpec.preset("coarse", (-0.4, 0.7, 0.0))
    b = ClassicalUpdater(grid).update(Belief.prior(grid, 15), fuse_nothing(grid))
    assert torch.equal(b.alpha, torch.ones_like(b.alpha))


def fuse_nothing(grid):
    from mem_maniskill.mapping.fusion import Evidence

    x, y, z = grid.shape
    return Evidence(
        torch.zeros(1, x, y, z, dtype=torch.bool),
        torch.zeros(1, x, y, z, dtype=torch.bool),
        torch.full((1, x, y), -1),
    )


def test_a_class_no_frame_has_shown_gets_no_evidence(shelf_env):
    """The shipped observation CNABU on a real scene: as learned, classes no frame showed
    take cells of the map; by default they stay at the prior's 1 in every cell, so none
    does. A push shows nothing: its prediction keeps the unshown classes at 1 too."""
    u = shelf_env.unwrapped
    shelf_env.reset(seed=200_005)
    shown_only, learned = (
        load_observation_updater(),
        load_observation_updater(None, "cpu", "learned"),
    )
    grid = shown_only.grid
    b = {"s": Belief.prior(grid, NUM_CLASSES), "l": Belief.prior(grid, NUM_CLASSES)}
    views, seen, fused = view_sequence("fixed", u.task_config.shelf, 0), {0}, 0
    while fused < 4:
        p, t = next(views)
        if u.move_camera(p[None], t[None])[0].feasible:
            ev = fuse(Observation.from_frame(u.camera_frame()), grid)
            seen |= set(ev.semantic[ev.semantic >= 0].unique().tolist())
            b["s"], b["l"] = shown_only.update(b["s"], ev), learned.update(b["l"], ev)
            fused += 1
    unshown = torch.tensor([c not in seen for c in range(NUM_CLASSES)])
    assert unshown.any()
    # As learned: slivers of evidence, enough to take cells where nothing has any.
    assert set(b["l"].semantic_map()[0].unique().tolist()) - seen
    assert torch.equal(b["s"].lam[0, unshown], torch.ones_like(b["s"].lam[0, unshown]))
    assert set(b["s"].semantic_map()[0].unique().tolist()) <= seen
    assert b["s"].shown_classes()[0].tolist() == [not x for x in unshown.tolist()]
    swept = SweptVolume.band((0.03, 0.72), (0.03, 0.82), 0.09, (0.0075, 0.0725))
    pushed, _ = load_push_predictor().predict(b["s"], swept)
    assert torch.equal(pushed.lam[0, unshown], torch.ones_like(pushed.lam[0, unshown]))
    raw, _ = load_push_predictor(unshown_classes="learned").predict(b["s"], swept)
    assert bool((raw.lam[0, unshown] != 1).any())
    with pytest.raises(ValueError, match="unshown_classes='none': allowed"):
        load_observation_updater(None, "cpu", "none")
