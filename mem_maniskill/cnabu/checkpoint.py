"""CNABU checkpoints: what `mem train-cnabu` writes and inference reads. A checkpoint embeds
the network config and the grid, so a file is rebuilt and checked against the data it meets."""

from __future__ import annotations

import os
from dataclasses import asdict
from pathlib import Path

import torch

from mem_maniskill.fileio import save_atomic
from mem_maniskill.mapping.grid import GridSpec

CHECKPOINT_VERSION = 1


def save_checkpoint(
    path: Path, kind: str, model: torch.nn.Module, grid: GridSpec, extra: dict
) -> None:
    """Atomic checkpoint with everything needed to rebuild and check the model."""
    data = {
        "version": CHECKPOINT_VERSION,
        "kind": kind,
        "net": asdict(model.cfg),
        "grid": {k: v.tolist() for k, v in grid.to_dict().items()},
        "model": model.state_dict(),
        **extra,
    }
    save_atomic(path, lambda tmp: torch.save(data, tmp))


def slim_checkpoint(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    """Copy a checkpoint without optimizer/RNG state, weights in float16: what ships."""
    ck = load_checkpoint(src)
    keep = {
        k: ck[k] for k in ("version", "kind", "net", "grid", "epoch", "history", "train_config")
    }
    keep["model"] = {k: v.half() if v.is_floating_point() else v for k, v in ck["model"].items()}
    save_atomic(dst, lambda tmp: torch.save(keep, tmp))


def load_checkpoint(
    path: str | os.PathLike,
    grid: GridSpec | None = None,
    num_classes: int | None = None,
    kind: str | None = None,
) -> dict:
    """Read a CNABU checkpoint, checking its version, kind, grid and class count when given."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"CNABU checkpoint {path} not found")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises several types for corrupt files
        raise ValueError(
            f"{path}: not a readable CNABU checkpoint ({type(e).__name__}: {e})"
        ) from e
    if not isinstance(ck, dict) or ck.get("version") != CHECKPOINT_VERSION or "model" not in ck:
        raise ValueError(f"{path}: not a CNABU checkpoint of version {CHECKPOINT_VERSION}")
    if kind is not None and ck.get("kind") != kind:
        raise ValueError(f"{path}: a {ck.get('kind')!r} checkpoint, expected {kind!r}")
    ck_grid = GridSpec.from_dict(ck["grid"])
    if grid is not None and ck_grid != grid:
        raise ValueError(f"{path}: checkpoint grid {ck_grid} does not match {grid}")
    if num_classes is not None and ck["net"]["num_classes"] != num_classes:
        raise ValueError(
            f"{path}: checkpoint has {ck['net']['num_classes']} classes, data has {num_classes}"
        )
    return ck
