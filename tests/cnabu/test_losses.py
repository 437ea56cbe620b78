"""Evidential losses on hand-made cases, and network output contracts."""

import pytest
import torch

from mem_maniskill.cnabu.losses import beta_loss, dirichlet_loss, kl_to_uniform
from mem_maniskill.cnabu.networks import NetConfig, ObservationCNABU
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import Evidence
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.swept import SweptVolume


def test_perfect_evidence_gives_low_loss_and_wrong_evidence_high():
    target = torch.tensor([2, 0, 1])
    right = torch.ones(3, 4)
    right[torch.arange(3), target] = 100.0
    wrong = torch.ones(3, 4)
    wrong[torch.arange(3), (target + 1) % 4] = 100.0
    uniform = torch.ones(3, 4)
    for kl in (0.0, 1.0):
        lr, lw, lu = (dirichlet_loss(a, target, kl) for a in (right, wrong, uniform))
        assert lr < 0.05 < lu < lw
    # Confidently wrong evidence is punished by the KL term as well.
    assert dirichlet_loss(wrong, target, 1.0) > dirichlet_loss(wrong, target, 0.0) + 1.0


def test_kl_is_zero_at_the_prior_and_positive_elsewhere():
    assert float(kl_to_uniform(torch.ones(5, 15), dim=1).abs().max()) < 1e-5
    assert float(kl_to_uniform(torch.tensor([[5.0, 1.0, 1.0]]), dim=1)) > 0.5


def test_beta_loss_orders_like_the_dirichlet_one():
    occ = torch.tensor([True, False, True])
    good = beta_loss(torch.tensor([50.0, 1.0, 50.0]), torch.tensor([1.0, 50.0, 1.0]), occ, 1.0)
    bad = beta_loss(torch.tensor([1.0, 50.0, 1.0]), torch.tensor([50.0, 1.0, 50.0]), occ, 1.0)
    prior = beta_loss(torch.ones(3), torch.ones(3), occ, 1.0)
    assert good < prior < bad
    assert torch.isclose(
        prior, torch.tensor(1.0)
    )  # E[-log p] under Beta(1, 1) = psi(2) - psi(1) = 1


def test_network_shapes_and_evidence_at_least_one_on_random_input():
    torch.manual_seed(0)
    grid = GridSpec.preset("coarse", (0.0, 0.0, 0.0))
    model = ObservationCNABU(NetConfig(width=8))
    belief = Belief(
        1 + 5 * torch.rand(2, 80, 40, 26),
        1 + 5 * torch.rand(2, 80, 40, 26),
        1 + 5 * torch.rand(2, 15, 80, 40),
    )
    ev = Evidence(
        torch.rand(2, 80, 40, 26) > 0.9,
        torch.rand(2, 80, 40, 26) > 0.5,
        torch.randint(-1, 15, (2, 80, 40)),
    )
    out = model(belief, ev)
    assert out.alpha.shape == (2, *grid.shape) and out.lam.shape == (2, 15, 80, 40)
    for t in (out.alpha, out.beta, out.lam):
        assert bool(torch.isfinite(t).all()) and float(t.min()) >= 1.0


def test_push_model_keeps_unchanged_cells_and_outputs_probabilities():
    from mem_maniskill.cnabu.networks import PushCNABU, push_maps

    torch.manual_seed(0)
    grid = GridSpec.preset("coarse", (-0.4, 0.7, 0.0))
    maps = push_maps(SweptVolume.band((0.0, 0.75), (0.0, 0.9), 0.09, (0.0075, 0.0725)), grid)
    assert maps.shape == (5, 80, 40)
    swept = maps[0] > 0
    assert swept[40, 10] and not swept[10, 10]  # x = 0.005, y = 0.805 is on the stroke
    model = PushCNABU(NetConfig(width=8, base="prior"))
    belief = Belief(
        1 + 5 * torch.rand(1, 80, 40, 26),
        1 + 5 * torch.rand(1, 80, 40, 26),
        1 + 5 * torch.rand(1, 15, 80, 40),
    )
    with torch.no_grad():
        out, p = model(belief, maps[None])
    assert p.shape == (1, 80, 40) and float(p.min()) >= 0 and float(p.max()) <= 1
    assert float(out.alpha.min()) >= 1 and float(out.lam.min()) >= 1
    # P(changed) ~ 0 keeps the prior exactly; ~ 1 takes the prediction.
    head = model.net.head
    with torch.no_grad():
        head.weight[-1].zero_()
        head.bias[-1] = -30.0
        kept, p0 = model(belief, maps[None])
        head.bias[-1] = 30.0
        moved, p1 = model(belief, maps[None])
    assert float(p0.max()) < 1e-9 and float(p1.min()) > 1 - 1e-9
    assert torch.allclose(kept.alpha, belief.alpha) and torch.allclose(kept.lam, belief.lam)
    assert not torch.allclose(moved.alpha, belief.alpha)


def test_rigid_base_push_model_starts_as_the_rigid_prediction():
    from mem_maniskill.cnabu.networks import PushCNABU, push_maps

    torch.manual_seed(0)
    grid = GridSpec.preset("coarse", (-0.4, 0.7, 0.0))
    maps = push_maps(SweptVolume.band((0.0, 0.75), (0.0, 0.9), 0.09, (0.0, 0.07)), grid)
    belief, rigid = (
        Belief(
            1 + 5 * torch.rand(1, 80, 40, 26),
            1 + 5 * torch.rand(1, 80, 40, 26),
            1 + 5 * torch.rand(1, 15, 80, 40),
        )
        for _ in range(2)
    )
    model = PushCNABU(NetConfig(width=8, base="rigid"))
    with torch.no_grad():
        out, p = model(belief, maps[None], rigid)
    # Zero-initialised correction: exactly the rigid prediction (up to softplus round trips).
    assert torch.allclose(out.alpha, rigid.alpha, rtol=1e-4)
    assert torch.allclose(out.lam, rigid.lam, rtol=1e-4)
    assert p.shape == (1, 80, 40)
    with pytest.raises(ValueError, match="rigid prediction"):
        model(belief, maps[None])
    with pytest.raises(ValueError, match="base='none'.*allowed 'prior', 'rigid'"):
        PushCNABU(NetConfig(width=8, base="none"))
