"""Small file helpers shared by the jobs: atomic JSON writes, configs to and from JSON."""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write `text` to a temporary file, then rename it over `path`: a reader never sees a
    half-written file, and a crash leaves the previous version."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json_atomic(path: str | os.PathLike, data) -> None:
    """`data` as JSON, written atomically (`write_text_atomic`)."""
    write_text_atomic(path, json.dumps(data, indent=1))


def config_json(cfg) -> dict:
    """A dataclass config as plain JSON values (paths as strings, tuples as lists)."""
    return json.loads(json.dumps(asdict(cfg), default=str))


def config_from_dict(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """The dataclass config `cls` with the fields in `data` (nested dataclasses from nested
    mappings, tuples from lists), the rest at their defaults; ValueError naming any unknown
    key and the allowed ones. The inverse of `config_json`."""
    if not isinstance(data, dict):
        raise ValueError(f"{prefix or 'config'}: expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise ValueError(
            f"unknown key(s) {sorted(prefix + k for k in unknown)}; allowed: {sorted(fields)}"
        )
    kwargs = {}
    for name, value in data.items():
        default = getattr(cls(), name)
        if dataclasses.is_dataclass(default):
            kwargs[name] = config_from_dict(type(default), value, prefix=f"{prefix}{name}.")
        elif isinstance(default, tuple):
            if not isinstance(value, list | tuple) or len(value) != len(default):
                raise ValueError(
                    f"{prefix}{name}={value!r}: expected a list of {len(default)} values"
                )
            kwargs[name] = tuple(_scalar(f"{prefix}{name}", v, d) for v, d in zip(value, default))
        elif default is None or value is None:  # optional fields (e.g. a weights path)
            kwargs[name] = value
        else:
            kwargs[name] = _scalar(f"{prefix}{name}", value, default)
    return cls(**kwargs)


def _scalar(key: str, value: Any, default: Any) -> Any:
    """`value` as the type of `default`, or ValueError naming `key`: no silent conversion of
    a string to a number or of 15.7 to 15."""
    kind = type(default)
    number = isinstance(value, int | float) and not isinstance(value, bool)
    ok = {
        bool: isinstance(value, bool),
        int: number and float(value).is_integer(),
        float: number,
        str: isinstance(value, str),
    }.get(kind)
    if ok is None:  # other types (paths, enums): convert as before
        return kind(value)
    if not ok:
        raise ValueError(f"{key}={value!r}: expected {kind.__name__}")
    return kind(value)
