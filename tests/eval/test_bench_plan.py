"""`mem bench plan`: its method filter and the comparison of two runs' actions."""

import pytest

from mem_maniskill.cli import BenchConfig
from mem_maniskill.eval.bench import _same_selections, bench_plan


def _step(kind, vig_push, best=None, push=None):
    step = {"kind": kind, "vig_push": vig_push, "vig_best_view": best}
    return step | ({"push": push} if push else {})


def test_same_selections_compares_actions_and_gains():
    push = {"start": [0.0, 0.7], "direction": [0.0, 1.0], "length": 0.1}
    a = [_step("view", []), _step("push", [10.0, 12.5], 5.0, push), _step("view", [3.0], 2.0)]
    b = [_step("view", []), _step("push", [10.001, 12.5], 5.0, push), _step("view", [3.0], 2.5)]
    same, diff = _same_selections(a, b)
    assert same and diff == pytest.approx(0.5)
    other = dict(push, length=0.2)
    assert not _same_selections(a, [a[0], _step("push", [10.0, 12.5], 5.0, other), a[2]])[0]
    assert not _same_selections(a, a[:2])[0]
    assert not _same_selections(a, [a[0], _step("view", [10.0, 12.5], 5.0), a[2]])[0]


def test_unknown_methods_are_refused_before_any_work():
    with pytest.raises(ValueError, match="methods: 'nbv'.*pomdp-cnabu-informed"):
        bench_plan(BenchConfig("plan", methods=("pomdp-cnabu-push", "nbv")))
