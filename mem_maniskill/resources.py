"""Package data: the top-level `assets/` and `tasks/` folders, found through the package.

An installed wheel carries them as `mem_maniskill/assets` and `mem_maniskill/tasks` (mapped in
by `pyproject.toml`) and `importlib.resources` finds them there; a source checkout on
`sys.path` (not installed) uses the folders beside the package.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path
from typing import Literal

DATA_FOLDERS = ("assets", "tasks")


def data_dir(name: Literal["assets", "tasks"]) -> Path:
    """The folder of package data `name`; FileNotFoundError if neither location has it."""
    if name not in DATA_FOLDERS:
        raise ValueError(f"name={name!r}: allowed {', '.join(DATA_FOLDERS)}")
    root = Path(str(importlib.resources.files("mem_maniskill") / name))  # installed
    if not root.is_dir():
        root = Path(__file__).resolve().parents[1] / name  # a source checkout
    if not root.is_dir():
        raise FileNotFoundError(f"package data folder {name}/ not found (looked at {root})")
    return root


def asset_path(*parts: str) -> Path:
    """A file or folder under `assets/`, e.g. `asset_path("weights", "cnabu_obs.pt")`."""
    return data_dir("assets").joinpath(*parts)
