"""The report's pushing numbers on hand-made episodes: how often a push was preferred, and
whether the map recovered three views after each executed push."""

import pytest

from mem_maniskill.eval.report import Episode, push_behaviour
from mem_maniskill.eval.suite import EpisodeKey
from mem_maniskill.planning.pushes import Push
from mem_maniskill.planning.records import PushEvents, StepRecord


def _step(k: int, kind: str, sem: float, vig_push=(), best=None, executed=True) -> StepRecord:
    push = Push((0.0, 0.7, 0.06), (1.0, 0.0, 0.0), 0.1) if kind == "push" else None
    events = PushEvents(executed, 0.1, [], [], "ok") if kind == "push" else None
    return StepRecord(
        step=k, kind=kind, vig_nbv=100.0, vig_best_view=best, vig_push=list(vig_push),
        push_candidates=len(vig_push), certainty=0.5, displacement_m=0.0,
        view_selection_s=0.1, push_selection_s=0.1, iteration_s=0.2, push=push, events=events,
        occ_miou=0.7, sem_miou=sem, sem_miou_gt=sem, occ_ece=0.0, sem_ece=0.0,
    )  # fmt: skip


def test_recovery_and_preference_of_pushes():
    one = [
        _step(1, "view", 0.50),
        _step(2, "push", 0.30, vig_push=(500.0,), best=200.0),  # 500 > 2 x 200: preferred
        _step(3, "view", 0.40, vig_push=(300.0,), best=200.0),  # not preferred
        _step(4, "view", 0.45),
        _step(5, "view", 0.55),  # 3 views after the push: +0.05, recovered
        _step(6, "push", 0.20, vig_push=(250.0,)),  # against 2 x vig_nbv 100: preferred
        _step(7, "view", 0.30),  # fewer than 3 views follow: not scored
    ]
    two = [
        _step(1, "view", 0.6),
        _step(2, "push", 0.4),
        *(_step(k, "view", 0.5) for k in (3, 4, 5)),
    ]
    eps = [
        Episode(EpisodeKey("pomdp-cnabu-push", 1, 0), {"num_pushes": 2}, one),
        Episode(EpisodeKey("pomdp-cnabu-push", 2, 0), {"num_pushes": 1}, two),
        Episode(EpisodeKey("pomdp-cnabu-push", 3, 0), {"num_pushes": 0}, [_step(1, "view", 0.5)]),
    ]
    r = push_behaviour(eps, delta_view=2.0)
    assert (r.episodes, r.episodes_with_pushes, r.pushes_per_episode) == (3, 2, 1.0)
    assert r.push_preferred_pct == pytest.approx(100 * 2 / 3, abs=0.05)
    assert r.recovery_pushes == 2
    assert r.recovery_sem.mean == pytest.approx((0.05 - 0.1) / 2, abs=1e-4)
    assert r.recovered_pct == 50.0 and r.recovery_occ.mean == 0.0


def test_maps_after_10_20_and_the_budget():
    """at_steps reads each episode's map after k actions; an episode that ended early counts
    with its last map."""
    from mem_maniskill.eval.report import at_steps

    full = [_step(k, "view", k / 100) for k in range(1, 26)]
    short = [_step(k, "view", 0.5) for k in range(1, 13)]  # ended after 12 actions
    eps = [
        Episode(EpisodeKey("random-view", 1, 0), {}, full),
        Episode(EpisodeKey("random-view", 2, 0), {}, short),
    ]
    rows = at_steps(eps, budget=25)
    assert [r.step for r in rows] == [10, 20, 25]
    assert [r.episodes for r in rows] == [2, 2, 2]
    assert rows[0].sem_miou.mean == pytest.approx((0.10 + 0.5) / 2)
    assert rows[1].sem_miou.mean == pytest.approx((0.20 + 0.5) / 2)
    assert rows[2].sem_miou.mean == pytest.approx((0.25 + 0.5) / 2)
    assert [r.step for r in at_steps(eps, budget=40)] == [10, 20, 40]
