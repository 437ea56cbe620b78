"""Dispatch of independent jobs to worker processes or to a Ray cluster, results as they finish.

One way for every long job (`mem generate`, `mem eval-planning`) to spread its work: a local
`forkserver` pool (rendering hangs forked workers) or, with `ray`, one Ray task per job with
one CPU each. Ray is an optional dependency (`pip install .[ray]`), imported only when used.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import TypeVar

J = TypeVar("J")
R = TypeVar("R")


class WorkerDied(RuntimeError):
    """A worker process ended without returning (a crash in native code such as a simulator
    segfault, or the out-of-memory killer). `unfinished` holds the indices of the jobs that had
    no result; every finished result was yielded before this was raised."""

    def __init__(self, unfinished: list[int]):
        self.unfinished = unfinished
        super().__init__(
            f"a worker process died without a result (killed by a signal: a crash in native "
            f"code or out of memory); jobs {unfinished} are unfinished"
        )


def end_workers_on_sigterm() -> None:
    """Make SIGTERM (`kill PID`) end this process's worker processes too, then exit (143).

    By default SIGTERM kills only this process: the workers of a forkserver pool (and of SB3's
    SubprocVecEnv) are not in its signal path and would run their current job to the end
    with nobody to take the result. Ctrl-C reaches the whole process group and needs no help."""

    def _end(signum: int, frame) -> None:
        for child in mp.active_children():
            child.terminate()
        raise SystemExit(128 + signum)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _end)


def connect_ray(address: str, num_cpus: int) -> None:
    """Join the Ray cluster at `address` ('auto': the one `ray start` runs on this machine;
    'local': start a private one with `num_cpus` CPUs); ValueError if there is none."""
    try:
        import ray
    except ImportError as e:
        raise ValueError(f"ray={address!r}: Ray is not installed; pip install '.[ray]'") from e
    if ray.is_initialized():
        return
    try:
        if address == "local":
            # Ray starts its workers at nice 15 (background work): on a busy machine the
            # episodes, which are this run's work, then get a few % of a CPU each.
            os.environ.setdefault("RAY_worker_niceness", "0")
            ray.init(num_cpus=num_cpus, include_dashboard=False)
        else:
            ray.init(address=address)
    except ConnectionError as e:
        raise ValueError(
            f"ray={address!r}: no Ray cluster reachable ({e}); start one with `ray start --head` "
            "or use ray='local'"
        ) from e


def unordered_map(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    workers: int,
    ray: str | None = None,
    max_tasks_per_worker: int | None = None,
) -> Iterator[R]:
    """`fn(job)` for every job, yielded in order of completion: in `workers` processes, or
    as Ray tasks of one CPU each (`ray`: see `connect_ray`). Either way each job runs in a
    worker process, never in this one. `fn` must be a module-level function. A worker
    process is replaced after `max_tasks_per_worker` jobs (memory)."""
    if workers < 1:
        raise ValueError(f"workers={workers}: must be >= 1")
    if not jobs:
        return
    if ray is not None:
        yield from _ray_map(fn, jobs, ray, workers, max_tasks_per_worker)
    else:
        yield from _pool_map(fn, jobs, workers, max_tasks_per_worker)


def _pool_map(
    fn: Callable[[J], R], jobs: Sequence[J], workers: int, max_tasks: int | None
) -> Iterator[R]:
    """Local forkserver processes. Unlike `multiprocessing.Pool`, which waits forever for the
    job of a worker that died, a dead worker ends the map with `WorkerDied`. Workers are
    replaced after `max_tasks` jobs by running the jobs in rounds of `workers * max_tasks`,
    each in a fresh pool (`ProcessPoolExecutor(max_tasks_per_child=...)` deadlocks on
    Python 3.11 once its workers have retired)."""
    size = len(jobs) if max_tasks is None else workers * max_tasks
    for lo in range(0, len(jobs), size):
        try:
            yield from _round(fn, jobs[lo : lo + size], workers)
        except WorkerDied as e:
            rest = list(range(lo + size, len(jobs)))
            raise WorkerDied([lo + i for i in e.unfinished] + rest) from e


def _round(fn: Callable[[J], R], jobs: Sequence[J], workers: int) -> Iterator[R]:
    """One pool of `workers` processes over `jobs`, results as they finish."""
    pool = ProcessPoolExecutor(min(workers, len(jobs)), mp_context=mp.get_context("forkserver"))
    index = {pool.submit(fn, j): i for i, j in enumerate(jobs)}
    pending = set(index)
    try:
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            broken = [f for f in done if isinstance(f.exception(), BrokenProcessPool)]
            for f in sorted(done, key=index.__getitem__):  # a batch of results in job order
                if f not in broken:
                    yield f.result()
            if broken:
                raise WorkerDied(sorted(index[f] for f in [*broken, *pending]))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


class WorkerPool:
    """A persistent local pool whose workers keep what `initializer` built (a simulator env)
    across `map` calls. A worker that dies raises `WorkerDied` instead of hanging (as
    `multiprocessing.Pool.map` would); the next `map` starts a fresh pool."""

    def __init__(self, workers: int, initializer: Callable[..., None], initargs: tuple = ()):
        if workers < 1:
            raise ValueError(f"workers={workers}: must be >= 1")
        self.workers, self._init, self._initargs = workers, initializer, initargs
        self._pool: ProcessPoolExecutor | None = None

    def map(self, fn: Callable[[J], R], jobs: Sequence[J]) -> list[R]:
        """`fn(job)` for every job, in job order."""
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=mp.get_context("forkserver"),
                initializer=self._init,
                initargs=self._initargs,
            )
        futures = [self._pool.submit(fn, j) for j in jobs]
        wait(futures)
        dead = [i for i, f in enumerate(futures) if isinstance(f.exception(), BrokenProcessPool)]
        if dead:
            self.close()
            raise WorkerDied(dead)
        return [f.result() for f in futures]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _ray_map(
    fn: Callable[[J], R], jobs: Sequence[J], address: str, workers: int, max_calls: int | None
) -> Iterator[R]:
    import ray

    connect_ray(address, workers)
    task = ray.remote(num_cpus=1, max_calls=max_calls or 0)(fn)
    pending = [task.remote(j) for j in jobs]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:  # interrupted: do not leave the cluster busy
            ray.cancel(ref, force=True)
