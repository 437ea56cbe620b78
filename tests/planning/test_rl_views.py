"""The RL view proposer's test-time repeat avoidance, with a policy file on a belief."""

import pytest
import torch

from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.planning.loop import DEFAULT_POLICY
from mem_maniskill.planning.proposers import RepeatAvoidance, ViewCandidate

SHELF = ShelfGeometry()
GRID = GridSpec.preset("coarse", SHELF.interior_min)


def _view(position, target) -> ViewCandidate:
    return ViewCandidate(torch.tensor(position), torch.tensor(target))


def test_a_repeat_is_near_in_position_and_direction():
    rule = RepeatAvoidance(distance_m=0.1, angle_deg=15)
    past = [_view((0.0, 0.4, 0.2), (0.0, 0.9, 0.1))]
    p = torch.tensor([[0.05, 0.4, 0.2], [0.05, 0.4, 0.2], [0.3, 0.4, 0.2]])
    t = torch.tensor([[0.05, 0.9, 0.1], [0.6, 0.9, 0.1], [0.3, 0.9, 0.1]])
    assert rule.repeats(p, t, past).tolist() == [True, False, False]  # turned 45 deg; 30 cm off
    assert not rule.repeats(p, t, []).any()
    with pytest.raises(ValueError, match="repeats.angle_deg=0"):
        RepeatAvoidance(angle_deg=0).validate("repeats.")


def test_the_policy_leaves_a_view_it_has_executed(tmp_path):
    """With repeat avoidance a policy whose own view repeats an executed one takes the first
    of its draws that does not (an untrained policy: its distribution is wide); without it,
    or when every draw repeats (the shipped policy with a rule that makes every view a
    repeat), the policy's own view."""
    from mem_maniskill.planning.rl_views import RLViews
    from mem_maniskill.rl.policy import save_policy, untrained_sac

    wide = tmp_path / "untrained.zip"
    save_policy(untrained_sac(10, seed=0), wide)
    belief = Belief.prior(GRID, NUM_CLASSES)
    plain = RLViews(SHELF, GRID, wide, repeats=RepeatAvoidance(policy_samples=0))
    avoid = RLViews(SHELF, GRID, wide)  # the default: 32 draws
    first = plain.view_for(belief)
    assert all(torch.equal(a, b) for a, b in zip(first, avoid.view_for(belief)))  # nothing seen
    for proposer in (plain, avoid):
        proposer.executed.append(ViewCandidate(*first))
    rule = avoid.repeats
    again = plain.view_for(belief)
    assert rule.repeats(again[0][None], again[1][None], plain.executed).all()  # the same view
    moved = avoid.view_for(belief)
    assert not rule.repeats(moved[0][None], moved[1][None], avoid.executed).any()
    everything = RepeatAvoidance(distance_m=10.0, angle_deg=180.0)
    shipped = RLViews(SHELF, GRID, DEFAULT_POLICY, repeats=everything)
    own = shipped.view_for(belief)
    shipped.executed.append(ViewCandidate(*own))
    assert all(torch.equal(a, b) for a, b in zip(own, shipped.view_for(belief)))


def test_the_draws_of_a_step_are_seeded_by_the_episode_and_the_step():
    """The k-th view's samples come from a stream of (seed, k): the same episode draws the
    same views whatever else ran in between (VIG_push queries, other episodes in the process);
    another seed draws others."""
    from mem_maniskill.planning.rl_views import RLViews

    belief = Belief.prior(GRID, NUM_CLASSES)

    def second_view(seed: int, queries: int) -> torch.Tensor:
        views = RLViews(SHELF, GRID, DEFAULT_POLICY, seed=seed)
        views.executed.append(ViewCandidate(*views.view_for(belief)))  # the next one repeats it
        for _ in range(queries):
            views.view_for(belief)  # as the selector queries predicted beliefs
        torch.rand(5)  # unrelated use of the global stream
        return next(views.candidates(belief, set())).position

    first = second_view(3, 0)
    assert torch.equal(first, second_view(3, 4))
    assert not torch.equal(first, second_view(4, 0))


def test_the_draw_streams_of_two_episodes_never_share_a_step():
    """Each (seed, step) pair has its own stream: step 1000 of episode 1 and step 0 of
    episode 2 draw differently (a stream seeded by seed * 1000 + step would be the same);
    a pair draws the same numbers every time."""
    from mem_maniskill.planning.rl_views import draw_stream

    def draws(seed: int, step: int) -> torch.Tensor:
        return torch.rand(8, generator=draw_stream(seed, step))

    assert not torch.equal(draws(1, 1000), draws(2, 0))
    assert torch.equal(draws(1, 1000), draws(1, 1000))
    firsts = {float(draws(seed, step)[0]) for seed in range(20) for step in range(60)}
    assert len(firsts) == 20 * 60


def test_the_fixed_set_ranking_puts_non_repeats_first():
    from mem_maniskill.planning.proposers import POMDPViews
    from mem_maniskill.planning.vig import VIGConfig

    belief = Belief.prior(GRID, NUM_CLASSES)
    cfg = VIGConfig(stride=32)
    plain = POMDPViews(SHELF, GRID, cfg, lookahead=False)
    avoid = POMDPViews(SHELF, GRID, cfg, lookahead=False, repeats=RepeatAvoidance(fixed_set=True))
    best = next(plain.candidates(belief, set()))
    for proposer in (plain, avoid):
        proposer.observed(best, None)
    rule = avoid.repeats

    def flags(ranked):
        return [bool(rule.repeats(c.position[None], c.target[None], [best])) for c in ranked]

    before = flags(plain.candidates(belief, {best.index}))
    ranked = list(avoid.candidates(belief, {best.index}))
    after = flags(ranked)
    assert before != sorted(before)  # the plain ranking mixes repeats in
    assert after == sorted(after) and sum(after) == sum(before) > 0  # repeats come last
    assert len(ranked) == 299


def test_a_failed_attempt_enters_the_history_as_the_training_env_records_it():
    """`unreached`: the policy's own action with an empty height map joins the history (the
    policy's observation changes), no view counts as executed, and the next step draws from
    the stream of the next step."""
    from mem_maniskill.planning.rl_views import RLViews, draw_stream

    belief = Belief.prior(GRID, NUM_CLASSES)
    views = RLViews(SHELF, GRID, DEFAULT_POLICY, seed=5)
    before = views._observe(belief)
    own = next(views.candidates(belief, set()))
    action = views.space.to_action(own.position, own.target, SHELF)[0]
    views.history.heights.fill_(1.0)  # as if views had observed; the attempt observes nothing
    views.unreached(own)
    after = views._observe(belief)
    assert views.executed == [] and views.failed_attempts == 1
    assert torch.allclose(views.history.actions[0, -1], action.clamp(-1, 1), atol=1e-5)
    assert views.history.heights[0, -1].abs().sum() == 0
    assert (views.history.heights[0, :-1] == 1).all()  # the older maps shifted, kept
    assert not torch.equal(before["actions"], after["actions"])
    stream = views._stream()
    assert torch.equal(torch.rand(4, generator=stream), torch.rand(4, generator=draw_stream(5, 1)))
