"""Small file helpers shared by the jobs: atomic JSON writes and configs as JSON."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path

LOCK_NAME = ".lock"


def write_json_atomic(path: str | os.PathLike, data) -> None:
    """Write `data` as JSON to a temporary file, then rename it over `path`: a reader never
    sees a half-written file, and a crash leaves the previous version."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def config_json(cfg) -> dict:
    """A dataclass config as plain JSON values (paths as strings, tuples as lists)."""
    return json.loads(json.dumps(asdict(cfg), default=str))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


@contextlib.contextmanager
def output_lock(folder: str | os.PathLike) -> Iterator[Path]:
    """Own `folder` for the duration of a job: creates it and `folder/.lock` (holding this
    process id) exclusively; a second writer gets a RuntimeError naming the owner. A lock left
    by a process that no longer runs is taken over."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_NAME
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            break
        except FileExistsError:
            text = lock.read_text().strip()
            owner = int(text) if text.isdigit() else -1
            if owner > 0 and _pid_alive(owner):
                raise RuntimeError(
                    f"out={folder}: another run (pid {owner}) is writing this folder; "
                    "wait for it or choose another --out"
                ) from None
            lock.unlink(missing_ok=True)  # stale: its process is gone
    else:
        raise RuntimeError(f"out={folder}: could not take the lock {lock}")
    with os.fdopen(fd, "w") as f:
        f.write(str(os.getpid()))
    try:
        yield folder
    finally:
        lock.unlink(missing_ok=True)
