"""CNABU datasets on disk: HDF5 shards of scenes, each with its ground truth and a sequence
of view evidences, plus a JSON manifest (seeds, config, counts).

Layout of a shard file `shard_NNNNN.h5`: one group per scene `scene_<seed>` holding
`gt_occupancy` [X,Y,Z] bool, `gt_semantics` [X,Y] uint8, `ev_occupied` / `ev_free`
[K,X,Y,Z] bool, `ev_semantic` [K,X,Y] int8 (-1 unseen), `actions` [K,6]; attributes `seed`;
and, for push data, a subgroup `pushes` with one group `0`, `1`, ... per push, each executed
from the same state after the views (attributes `start`, `end`, `width`, `z`, `heading`,
`roll`, `footprint` (the gripper's corners at the start), `collision`; `gt_occupancy_after`,
`gt_semantics_after`, per-object `displacement`; with `mem generate --post-views M`, also
the evidence of M views of the scene after the push: `ev_occupied_after`, `ev_free_after`
[M,X,Y,Z], `ev_semantic_after` [M,X,Y], `actions_after` [M,6]). Shards of format 1 hold
at most one push, in a subgroup `push` (the oldest without `heading`, `roll`, `footprint`);
they read as a list of one.
Shards are written to a temporary name and renamed when complete, so a crashed run leaves
no half shard and a rerun resumes with the missing ones.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import h5py
import numpy as np
import torch

from mem_maniskill.fileio import read_json, save_atomic, write_json_atomic
from mem_maniskill.mapping.fusion import Evidence
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.swept import SweptVolume

MANIFEST = "manifest.json"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
SWEPT_KEYS = ("start", "end", "heading", "roll", "footprint", "z")


@dataclass
class PushRecord:
    """A physical push after the views: what the gripper swept and the scene after it."""

    swept: SweptVolume
    gt_occupancy_after: np.ndarray
    gt_semantics_after: np.ndarray
    displacement: np.ndarray
    collision: bool
    views_after: ViewEvidence | None = None
    """Views of the scene after the push (None: not recorded)."""

    @property
    def num_views_after(self) -> int:
        return 0 if self.views_after is None else self.views_after.num_views


@dataclass
class ViewEvidence:
    """The evidence of K views as numpy arrays: occupied / free [K,X,Y,Z] bool, semantic
    [K,X,Y] int8 (-1 unseen), the views' actions [K,6]."""

    occupied: np.ndarray
    free: np.ndarray
    semantic: np.ndarray
    actions: np.ndarray

    @property
    def num_views(self) -> int:
        return int(self.occupied.shape[0])

    def evidence(self, k: int) -> Evidence:
        """Evidence of view k as batched torch tensors (batch 1)."""
        return Evidence(
            torch.from_numpy(self.occupied[k])[None],
            torch.from_numpy(self.free[k])[None],
            torch.from_numpy(self.semantic[k].astype(np.int64))[None],
        )


@dataclass
class SceneRecord:
    """One scene: ground truth and the evidence of K views, as numpy arrays; the pushes
    executed after the views, each from the same pre-push state (none for view data)."""

    seed: int
    gt_occupancy: np.ndarray
    gt_semantics: np.ndarray
    ev_occupied: np.ndarray
    ev_free: np.ndarray
    ev_semantic: np.ndarray
    actions: np.ndarray
    pushes: list[PushRecord] = field(default_factory=list)

    @property
    def num_views(self) -> int:
        return int(self.ev_occupied.shape[0])

    def evidence(self, k: int) -> Evidence:
        """Evidence of view k as batched torch tensors (batch 1)."""
        views = ViewEvidence(self.ev_occupied, self.ev_free, self.ev_semantic, self.actions)
        return views.evidence(k)

    @property
    def pushes_seen_after(self) -> list[int]:
        """Indices of the pushes with views of the scene after them."""
        return [i for i, p in enumerate(self.pushes) if p.num_views_after]


def write_shard(path: Path, records: list[SceneRecord], grid: GridSpec) -> None:
    """Write scenes to `path` atomically (`save_atomic`)."""
    save_atomic(path, lambda tmp: _write_h5(tmp, records, grid))


def _write_h5(tmp: Path, records: list[SceneRecord], grid: GridSpec) -> None:
    with h5py.File(tmp, "w") as f:
        f.attrs["format_version"] = FORMAT_VERSION
        for k, v in grid.to_dict().items():
            f.attrs[k] = v
        for r in records:
            g = f.create_group(f"scene_{r.seed}")
            g.attrs["seed"] = r.seed
            opts = dict(compression="gzip", compression_opts=4)
            g.create_dataset("gt_occupancy", data=r.gt_occupancy, **opts)
            g.create_dataset("gt_semantics", data=r.gt_semantics.astype(np.uint8), **opts)
            g.create_dataset("ev_occupied", data=r.ev_occupied, **opts)
            g.create_dataset("ev_free", data=r.ev_free, **opts)
            g.create_dataset("ev_semantic", data=r.ev_semantic.astype(np.int8), **opts)
            g.create_dataset("actions", data=r.actions.astype(np.float32))
            if r.pushes:
                pushes = g.create_group("pushes")
                for k, push in enumerate(r.pushes):
                    _write_push(pushes.create_group(str(k)), push, opts)


def _write_push(p: h5py.Group, push: PushRecord, opts: dict) -> None:
    sw = push.swept
    for k in ("start", "end", "z", "footprint"):
        p.attrs[k] = np.asarray(getattr(sw, k), dtype=np.float64)
    p.attrs["width"] = sw.width
    p.attrs["heading"] = sw.heading
    p.attrs["roll"] = sw.roll
    p.attrs["collision"] = bool(push.collision)
    p.create_dataset("gt_occupancy_after", data=push.gt_occupancy_after, **opts)
    p.create_dataset("gt_semantics_after", data=push.gt_semantics_after.astype(np.uint8), **opts)
    p.create_dataset("displacement", data=push.displacement.astype(np.float32))
    if push.views_after is not None:
        v = push.views_after
        p.create_dataset("ev_occupied_after", data=v.occupied, **opts)
        p.create_dataset("ev_free_after", data=v.free, **opts)
        p.create_dataset("ev_semantic_after", data=v.semantic.astype(np.int8), **opts)
        p.create_dataset("actions_after", data=v.actions.astype(np.float32))


def read_shard(path: Path) -> tuple[GridSpec, list[SceneRecord]]:
    """Read every scene of a shard; raises ValueError naming the file for a corrupt (a
    damaged block, a missing dataset or attribute) or foreign one."""
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise ValueError(f"{path}: not a readable HDF5 shard ({e})") from e
    with f:
        version = f.attrs.get("format_version")
        if version not in READABLE_VERSIONS:
            raise ValueError(
                f"{path}: format_version {version}, readable versions {READABLE_VERSIONS}"
            )
        try:
            return GridSpec.from_dict(f.attrs), [_read_scene(f[name]) for name in sorted(f)]
        except (KeyError, OSError, TypeError, ValueError, RuntimeError) as e:
            raise ValueError(f"{path}: a damaged HDF5 shard ({type(e).__name__}: {e})") from e


def _read_scene(g: h5py.Group) -> SceneRecord:
    return SceneRecord(
        int(g.attrs["seed"]),
        g["gt_occupancy"][()],
        g["gt_semantics"][()],
        g["ev_occupied"][()],
        g["ev_free"][()],
        g["ev_semantic"][()],
        g["actions"][()],
        _read_pushes(g),
    )


def _read_pushes(g: h5py.Group) -> list[PushRecord]:
    """The scene's pushes in execution order (format 1: the one `push` group, if any)."""
    if "pushes" in g:
        return [_read_push(g["pushes"][str(k)]) for k in range(len(g["pushes"]))]
    return [_read_push(g["push"])] if "push" in g else []


def _read_push(p: h5py.Group) -> PushRecord:
    a = p.attrs
    if "footprint" in a:
        swept = SweptVolume.from_dict({k: np.asarray(a[k]).tolist() for k in SWEPT_KEYS})
    else:  # shards written before the footprint was stored: the tool led along the stroke
        swept = SweptVolume.band(
            tuple(a["start"]), tuple(a["end"]), float(a["width"]), tuple(a["z"])
        )
    return PushRecord(
        swept,
        p["gt_occupancy_after"][()],
        p["gt_semantics_after"][()],
        p["displacement"][()],
        bool(p.attrs["collision"]),
        _read_views_after(p),
    )


def _read_views_after(p: h5py.Group) -> ViewEvidence | None:
    if "ev_occupied_after" not in p:
        return None
    return ViewEvidence(
        p["ev_occupied_after"][()],
        p["ev_free_after"][()],
        p["ev_semantic_after"][()],
        p["actions_after"][()],
    )


def write_manifest(root: Path, data: dict) -> None:
    write_json_atomic(root / MANIFEST, data)


def read_manifest(root: Path) -> dict:
    """The dataset's manifest; FileNotFoundError when there is none, a ValueError naming the
    file when it does not parse."""
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{root}: no {MANIFEST}; generate data with `mem generate`")
    data = read_json(path)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a dataset manifest")
    return data


class ShardCounts(NamedTuple):
    """What a shard holds (the manifest's `counts`, summed over shards)."""

    scenes: int
    views: int
    pushes: int
    post_views: int
    """Views of the scenes after their pushes."""


def shard_counts(records: list[SceneRecord]) -> ShardCounts:
    """What `records` hold, as a manifest counts them."""
    return ShardCounts(
        len(records),
        sum(r.num_views for r in records),
        sum(len(r.pushes) for r in records),
        sum(p.num_views_after for r in records for p in r.pushes),
    )


def finished_shards(paths: Sequence[Path], job: str) -> dict[str, ShardCounts]:
    """The counts of the shards of `paths` already written, by file name; a shard that does
    not read (damaged) is not finished: it is made again, and `job` says so."""
    counts = {}
    for path in paths:
        if path.exists():
            try:
                counts[path.name] = shard_counts(read_shard(path)[1])
            except ValueError as e:
                print(f"{job}: {e}; it is made again", flush=True)
    return counts


def refuse_other_config(root: Path, identity: dict) -> None:
    """ValueError when the dataset folder `root` holds data made with another config."""
    try:
        old = read_manifest(root)
    except FileNotFoundError:
        return
    if old.get("config") != identity:
        raise ValueError(
            f"{root} holds data made with another config (other settings: "
            f"{old.get('config')}); use a new --out"
        )


def write_dataset_manifest(
    root: Path,
    split: str,
    grid: GridSpec,
    num_classes: int,
    identity: dict,
    shards: dict[str, list[int]],
    counts: dict[str, ShardCounts],
    seconds: float,
) -> dict:
    """Write and return the manifest of `root`: `shards` (every planned shard's file name,
    in order, and its seeds), those of them in `counts` finished."""
    done = [name for name in shards if name in counts]
    manifest = {
        "split": split,
        "seeds": [s for name in done for s in shards[name]],
        "grid": {k: np.asarray(v).tolist() for k, v in grid.to_dict().items()},
        "num_classes": num_classes,
        "config": identity,
        "shards": done,
        "counts": {
            **{k: sum(getattr(counts[n], k) for n in done) for k in ShardCounts._fields},
            "shards_total": len(shards),
        },
        "complete": len(done) == len(shards),
        "seconds_this_run": round(seconds, 1),
    }
    write_manifest(root, manifest)
    return manifest


class SceneDataset:
    """All scenes of a generated dataset folder, loaded into memory (they are small)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        self.grid = GridSpec.from_dict(self.manifest["grid"])
        self.num_classes = int(self.manifest["num_classes"])
        self.records: list[SceneRecord] = []
        for shard in self.manifest["shards"]:
            grid, recs = read_shard(self.root / shard)
            if grid != self.grid:
                raise ValueError(f"{shard}: grid {grid} differs from the manifest's {self.grid}")
            self.records += recs
        if not self.records:
            raise ValueError(f"{root}: the dataset holds no scenes")

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[SceneRecord]:
        return iter(self.records)
