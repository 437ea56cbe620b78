"""`push_feasible`: the planner's verdict, with invalid input counted as infeasible."""

import pytest


@pytest.mark.parametrize(
    ("start", "direction", "length"),
    [
        ([0.0, 0.74], [0.0, 1.0], 0.5),  # too long
        ([0.0, 0.74], [0.0, 0.0], 0.1),  # no direction
        ([0.0, 0.74], [float("nan"), 1.0], 0.1),
    ],
)
def test_invalid_pushes_are_infeasible_not_errors(shelf_env, start, direction, length):
    u = shelf_env.unwrapped
    with pytest.raises(ValueError):
        u.plan_push(start, direction, length)
    assert u.push_feasible(start, direction, length) is False


def test_valid_pushes_get_the_planners_verdict(shelf_env):
    u = shelf_env.unwrapped
    for start, direction in (([-0.30, 0.74], [-1.0, 0.0]), ([0.0, 0.72], [0.0, 1.0])):
        assert u.push_feasible(start, direction, 0.2) == u.plan_push(start, direction, 0.2).feasible
