"""Configuration of the MEM shelf task: geometry, scene distribution, camera, seed splits.

The defaults are the benchmark's world (docs/architecture.md); `tasks/shelf.yaml` is the task
spec users edit and is loaded with `ShelfTaskConfig.from_yaml`. Every number of the world is a
field here.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from mem_maniskill.envs.catalogue import CATALOGUE
from mem_maniskill.fileio import config_from_dict
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.resources import data_dir


@dataclass
class SceneDistribution:
    """How cluttered scenes are drawn: 15-30 objects covering 35-40 % of the board, large
    ones biased to the front."""

    min_objects: int = 15
    max_objects: int = 30
    coverage: tuple[float, float] = (0.35, 0.40)
    """Range of the target fraction of board area covered by object footprints."""
    min_gap: float = 0.005
    """Minimum clearance between footprints and to the walls (m)."""
    front_bias: float = 3.0
    """Strength of the large-to-front / small-to-back bias (1 = uniform)."""
    large_front_half: bool = False
    """Hard rule: large items stand only in the front half of the board (else only biased)."""
    scale_xy: tuple[float, float] = (0.8, 1.2)
    """Range of each instance's x and y scale factors (drawn independently per axis)."""
    scale_z: tuple[float, float] = (0.9, 1.0)
    """Range of each instance's height scale factor."""
    min_hidden_objects: int = 4
    """A scene is hard when at least this many objects are invisible from every fixed view."""
    max_attempts: int = 4000
    """Placement attempts before giving up on reaching the coverage target."""
    settle_steps: int = 60
    """Physics steps run after placing objects so they come to rest."""

    def validate(self) -> None:
        if not 1 <= self.min_objects <= self.max_objects:
            raise ValueError(
                f"scene.min_objects={self.min_objects} and scene.max_objects={self.max_objects}: "
                "need 1 <= min_objects <= max_objects"
            )
        lo, hi = self.coverage
        if not 0.0 < lo <= hi < 0.9:
            raise ValueError(f"scene.coverage={self.coverage}: need 0 < low <= high < 0.9")
        if self.front_bias < 1.0:
            raise ValueError(f"scene.front_bias={self.front_bias}: must be >= 1")
        for name in ("scale_xy", "scale_z"):
            lo, hi = getattr(self, name)
            if not 0.0 < lo <= hi:
                raise ValueError(f"scene.{name}={getattr(self, name)}: need 0 < min <= max")
        if self.min_hidden_objects < 0:
            raise ValueError(f"scene.min_hidden_objects={self.min_hidden_objects}: must be >= 0")
        if self.min_gap < 0:
            raise ValueError(f"scene.min_gap={self.min_gap}: must be >= 0")
        if self.max_attempts < 1:
            raise ValueError(f"scene.max_attempts={self.max_attempts}: must be >= 1")
        if self.settle_steps < 0:
            raise ValueError(f"scene.settle_steps={self.settle_steps}: must be >= 0")


@dataclass
class WristCamera:
    """The RGB-D camera rigidly mounted on the UR5 wrist (a RealSense-like sensor)."""

    width: int = 640
    height: int = 480
    fov_y_deg: float = 58.0
    """Vertical field of view; lower resolutions keep it, so fx = fy scales with height."""
    near: float = 0.07
    far: float = 1.5

    @property
    def fy(self) -> float:
        return self.height / 2 / math.tan(math.radians(self.fov_y_deg) / 2)

    def validate(self) -> None:
        if not (8 <= self.width <= 4096 and 8 <= self.height <= 4096):
            raise ValueError(f"camera.width/height={self.width}x{self.height}: allowed 8..4096")
        if not 10.0 <= self.fov_y_deg <= 120.0:
            raise ValueError(f"camera.fov_y_deg={self.fov_y_deg}: allowed 10..120")
        if not 0.0 < self.near < self.far:
            raise ValueError(f"camera.near={self.near}, camera.far={self.far}: need 0 < near < far")


@dataclass
class ObjectPhysics:
    """The objects' contact material and what counts as a fall or a tip (the task's `fail`)."""

    static_friction: float = 0.6
    dynamic_friction: float = 0.5
    restitution: float = 0.0
    fall_depth: float = 0.02
    """An object whose centre is this far below the board's top (or off the board) fell (m)."""
    tip_deg: float = 45.0
    """An object whose up axis tilts more than this from vertical tipped over (deg)."""

    def validate(self) -> None:
        if not 0.0 <= self.dynamic_friction <= self.static_friction <= 2.0:
            raise ValueError(
                f"physics.static_friction={self.static_friction}, dynamic_friction="
                f"{self.dynamic_friction}: need 0 <= dynamic <= static <= 2"
            )
        if not 0.0 <= self.restitution <= 1.0:
            raise ValueError(f"physics.restitution={self.restitution}: allowed 0..1")
        if self.fall_depth <= 0:
            raise ValueError(f"physics.fall_depth={self.fall_depth}: must be > 0")
        if not 0.0 < self.tip_deg < 90.0:
            raise ValueError(f"physics.tip_deg={self.tip_deg}: allowed (0, 90)")


@dataclass
class SeedSplits:
    """Disjoint seed ranges (inclusive start, exclusive end) for train/val/test scenes."""

    train: tuple[int, int] = (0, 100_000)
    val: tuple[int, int] = (100_000, 101_000)
    test: tuple[int, int] = (200_000, 201_000)

    def range(self, split: str) -> range:
        """The seeds of a split; raises ValueError for an unknown split name."""
        if split not in ("train", "val", "test"):
            raise ValueError(f"split={split!r}: allowed 'train', 'val', 'test'")
        lo, hi = getattr(self, split)
        return range(lo, hi)

    def validate(self) -> None:
        spans = sorted((self.train, self.val, self.test))
        for (_, a1), (b0, _) in zip(spans, spans[1:]):
            if a1 > b0:
                raise ValueError(f"splits overlap: {spans}")
        for name in ("train", "val", "test"):
            lo, hi = getattr(self, name)
            if not 0 <= lo < hi:
                raise ValueError(f"splits.{name}={(lo, hi)}: need 0 <= start < end")


@dataclass
class ShelfTaskConfig:
    """Everything that defines a MEM shelf task instance."""

    shelf: ShelfGeometry = field(default_factory=ShelfGeometry)
    scene: SceneDistribution = field(default_factory=SceneDistribution)
    camera: WristCamera = field(default_factory=WristCamera)
    splits: SeedSplits = field(default_factory=SeedSplits)
    physics: ObjectPhysics = field(default_factory=ObjectPhysics)

    def validate(self) -> ShelfTaskConfig:
        self.shelf.validate()
        self.scene.validate()
        self.camera.validate()
        self.physics.validate()
        self.splits.validate()
        tallest = max(c.height for c in CATALOGUE) * self.scene.scale_z[1]
        if tallest >= self.shelf.clear_height:
            raise ValueError(
                f"scene.scale_z={self.scene.scale_z}: the tallest instance ({tallest:.3f} m) "
                f"must fit under shelf.clear_height={self.shelf.clear_height}"
            )
        return self

    @classmethod
    def from_yaml(cls, path: str | os.PathLike) -> ShelfTaskConfig:
        """Load a task spec; unknown keys raise ValueError naming the key and allowed ones."""
        with open(path) as f:
            data = yaml.safe_load(f) or {}
        return config_from_dict(cls, data).validate()

    @classmethod
    def default(cls) -> ShelfTaskConfig:
        """The shipped task spec `tasks/shelf.yaml`."""
        return cls.from_yaml(tasks_dir() / "shelf.yaml")


def tasks_dir() -> Path:
    """The folder of YAML task specs (`$MEM_TASKS_DIR`, else the package's `tasks/`)."""
    d = Path(os.environ["MEM_TASKS_DIR"]) if "MEM_TASKS_DIR" in os.environ else data_dir("tasks")
    if not d.is_dir():
        raise FileNotFoundError(f"task spec folder {d} not found; set MEM_TASKS_DIR")
    return d
