"""Evaluations and checkpoints of `mem train-nbv` fall on their intervals, also after a resume."""

from mem_maniskill.rl.train import last_multiple


def test_a_resumed_run_keeps_the_interval_grid():
    assert last_multiple(1500, 2000) == 0  # resumed at 1500: the next evaluation is at 2000
    assert last_multiple(1500, 500) == 1500  # the checkpoint just written
    assert last_multiple(4100, 2000) == 4000
    assert last_multiple(0, 2000) == 0
