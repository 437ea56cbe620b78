"""View action space and the fixed view set."""

import pytest
import torch

from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.geometry.views import (
    RandomViewProposer,
    ViewSpace,
    fixed_views,
    random_views,
    spread_order,
)

SHELF = ShelfGeometry()


def test_action_space_maps_to_the_two_boxes_and_back():
    space = ViewSpace()
    a = torch.tensor([[-1, -1, -1, -1, -1, -1], [1, 1, 1, 1, 1, 1.0]])
    pos, tgt = space.to_world(a, SHELF)
    assert pos[0].tolist() == pytest.approx([-0.4, 0.40, 0.06])
    assert pos[1].tolist() == pytest.approx([0.4, 0.60, 0.26])
    assert tgt[0].tolist() == pytest.approx([-0.4, 0.80, 0.0])
    assert tgt[1].tolist() == pytest.approx([0.4, 1.00, 0.2])
    r = RandomViewProposer(0).propose(5)
    assert torch.allclose(space.to_action(*space.to_world(r, SHELF), SHELF), r, atol=1e-5)


def test_bad_actions_raise_naming_the_field():
    space = ViewSpace()
    with pytest.raises(ValueError, match="action"):
        space.to_world(torch.tensor([0, 0, 0, 0, 0, float("nan")]), SHELF)
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        space.to_world(torch.tensor([0, 0, 1.5, 0, 0, 0]), SHELF)
    with pytest.raises(ValueError, match="6 components"):
        space.to_world(torch.zeros(5), SHELF)


def test_fixed_set_has_300_views_in_front_looking_in():
    pos, tgt = fixed_views(SHELF)
    assert pos.shape == (300, 3) and tgt.shape == (300, 3)
    assert len({tuple(p) for p in pos.tolist()}) == 100
    assert len({tuple(t) for t in tgt.tolist()}) == 3
    assert (pos[:, 1] < SHELF.front_y).all() and (tgt[:, 1] > SHELF.front_y).all()
    order = spread_order(pos, tgt)
    assert sorted(order) == list(range(300))
    # The first views are spread out: pairwise > 0.2 m apart in (position, target).
    first = torch.cat([pos, tgt], -1)[order[:10]]
    d = torch.cdist(first, first) + 10 * torch.eye(10)
    assert float(d.min()) > 0.2


def test_random_views_are_the_seeded_actions_in_world_coordinates():
    stream = random_views(SHELF, 7)
    actions = RandomViewProposer(7).propose(3)
    pos, tgt = ViewSpace().to_world(actions, SHELF)
    for i in range(3):
        p, t = next(stream)
        assert torch.equal(p, pos[i]) and torch.equal(t, tgt[i])
