"""Small file helpers shared by the jobs: atomic JSON writes, configs to and from JSON."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import types
import typing
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any


def save_atomic(path: str | os.PathLike, save: Callable[[Path], object]) -> None:
    """Write a file through `save(tmp)` into a temporary file beside `path`, then rename it
    over `path`: a reader never sees a half-written file, and a crash leaves the previous
    version. The temporary name keeps the suffix (savers such as `np.savez` and SB3's `save`
    append theirs otherwise) and holds the process id (parallel workers never share it)."""
    path = Path(path)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        save(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """`text` written atomically (`save_atomic`)."""
    save_atomic(path, lambda tmp: tmp.write_text(text))


LOCK_NAME = ".lock"


def write_json_atomic(path: str | os.PathLike, data) -> None:
    """`data` as JSON, written atomically (`write_text_atomic`)."""
    write_text_atomic(path, json.dumps(data, indent=1))


def config_json(cfg) -> dict:
    """A dataclass config as plain JSON values (paths as strings, tuples as lists)."""
    return json.loads(json.dumps(asdict(cfg), default=str))


def config_from_dict(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """The dataclass config `cls` with the fields in `data`, the rest at their defaults. Each
    value is checked against the field's type (nested dataclasses, int, float, bool, str,
    tuples, Literal, optional fields, paths): no silent conversion of "wide" or 15.7 to a
    number or an integer; errors name the key. The inverse of `config_json`."""
    if not isinstance(data, dict):
        where = prefix.rstrip(".") or "config"
        raise ValueError(f"{where}: expected a mapping, got {type(data).__name__}")
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - fields
    if unknown:
        raise ValueError(
            f"unknown key(s) {sorted(prefix + k for k in unknown)}; allowed: {sorted(fields)}"
        )
    hints = typing.get_type_hints(cls)
    return cls(**{k: _typed(hints[k], v, prefix + k) for k, v in data.items()})


def _typed(hint: Any, value: Any, key: str) -> Any:
    """`value` checked against (and converted to) the type `hint`; ValueError naming `key`."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        return config_from_dict(hint, value, prefix=f"{key}.")
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in (a for a in args if a is not type(None)):
            try:
                return _typed(a, value, key)
            except ValueError as e:
                errors.append(str(e))
        raise ValueError(" or ".join(errors))
    if origin is typing.Literal:
        if value not in args:
            raise ValueError(f"{key}={value!r}: allowed {', '.join(map(repr, args))}")
        return value
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * (len(value) if isinstance(value, list | tuple) else 0)
        if not isinstance(value, list | tuple) or len(value) != len(args):
            raise ValueError(f"{key}={value!r}: expected a list of {len(args)} values")
        return tuple(_typed(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{key}={value!r}: expected a number")
        if not math.isfinite(value):
            raise ValueError(f"{key}={value!r}: must be finite")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{key}={value!r}: expected an integer")
        return value
    if hint in (bool, str):
        if not isinstance(value, hint):
            raise ValueError(f"{key}={value!r}: expected a {hint.__name__}")
        return value
    if isinstance(hint, type) and issubclass(hint, os.PathLike):
        if not isinstance(value, str | os.PathLike):
            raise ValueError(f"{key}={value!r}: expected a path")
        return hint(value)
    return value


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
