"""Small file helpers shared by the jobs: atomic JSON writes and configs as JSON."""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path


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
