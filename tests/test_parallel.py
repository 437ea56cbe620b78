"""The local worker pool: results as they finish, and a worker that dies is an error, not a hang."""

import os
import signal

import pytest

from mem_maniskill.parallel import WorkerDied, unordered_map


def _tenfold_or_crash(x: int) -> int:
    """A job that segfaults its worker on 2, as the simulator does on a bad contact."""
    if x == 2:
        os.kill(os.getpid(), signal.SIGSEGV)
    return 10 * x


def test_pool_yields_every_result():
    assert sorted(unordered_map(_tenfold_or_crash, [0, 1, 3, 4], workers=2)) == [0, 10, 30, 40]


def test_a_dead_worker_ends_the_map_naming_the_unfinished_jobs():
    got = []
    with pytest.raises(WorkerDied) as e:
        for r in unordered_map(_tenfold_or_crash, [0, 1, 2, 3], workers=1):
            got.append(r)
    assert got == [0, 10]  # the finished results came first
    assert e.value.unfinished == [2, 3]
    assert "died" in str(e.value)
