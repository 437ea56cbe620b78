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
from typing import Literal

import yaml

from mem_maniskill.envs.catalogue import CATALOGUE
from mem_maniskill.fileio import config_from_dict
from mem_maniskill.geometry.push import PushConfig
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.resources import data_dir

PHYSICS_HZ = 100
"""Physics steps per second of the task's simulation (and of the push rollout's, by default)."""
CONTROL_HZ = 20
"""Control steps per second of the task."""

Vec3 = tuple[float, float, float]
Joints = tuple[float, float, float, float, float, float]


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
    """Physics steps run after placing objects so they come to rest (whole control steps: a
    multiple of the physics steps per control step, 5 at 100 Hz physics and 20 Hz control)."""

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
    """Image width (px)."""
    height: int = 480
    """Image height (px)."""
    fov_y_deg: float = 58.0
    """Vertical field of view; lower resolutions keep it, so fx = fy scales with height."""
    near: float = 0.07
    """Nearest depth the sensor measures (m)."""
    far: float = 1.5
    """Farthest depth the sensor measures (m)."""

    @property
    def fy(self) -> float:
        """Focal length in pixels (fx = fy)."""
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
    """Static friction coefficient of objects, shelf and floor."""
    dynamic_friction: float = 0.5
    """Dynamic friction coefficient (at most the static one)."""
    restitution: float = 0.0
    """Bounciness of contacts (0: none)."""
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

    def tipped(self, up_z):
        """Where the world-z components `up_z` of objects' up axes tilt past `tip_deg`."""
        return up_z < math.cos(math.radians(self.tip_deg))


@dataclass
class SeedSplits:
    """Disjoint seed ranges (inclusive start, exclusive end) for train/val/test scenes."""

    train: tuple[int, int] = (0, 100_000)
    """Seeds of the training scenes."""
    val: tuple[int, int] = (100_000, 101_000)
    """Seeds of the validation scenes (model and method selection)."""
    test: tuple[int, int] = (200_000, 201_000)
    """Seeds of the test scenes (the benchmark)."""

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
class RenderCamera:
    """The fixed camera of `render_mode="rgb_array"` (videos): robot and shelf from the side."""

    position: Vec3 = (-1.05, -0.05, 0.80)
    """Camera position (world, m)."""
    target: Vec3 = (0.05, 0.72, 0.0)
    """Point the camera looks at (world, m)."""
    width: int = 640
    """Image width (px)."""
    height: int = 480
    """Image height (px)."""
    fov_y: float = 1.0
    """Vertical field of view (rad)."""
    near: float = 0.05
    """Near clipping distance (m)."""
    far: float = 10.0
    """Far clipping distance (m)."""

    def validate(self) -> None:
        if not (8 <= self.width <= 4096 and 8 <= self.height <= 4096):
            raise ValueError(f"render.width/height={self.width}x{self.height}: allowed 8..4096")
        if not 0.0 < self.fov_y < math.pi:
            raise ValueError(f"render.fov_y={self.fov_y}: allowed (0, pi) rad")
        if not 0.0 < self.near < self.far:
            raise ValueError(f"render.near={self.near}, render.far={self.far}: need 0 < near < far")
        if self.position == self.target:
            raise ValueError(f"render.position={self.position}: must differ from render.target")


@dataclass
class RobotSetup:
    """Where the UR5 stands and where it starts. Its base defines the world frame (the
    origin, z up; every other pose is given in it) and stands on a pedestal from the floor
    up to z = 0."""

    home_position: Vec3 = (0.0, 0.42, 0.22)
    """Camera position of the home configuration, taken at every reset (world, m)."""
    home_target: Vec3 = (0.0, 0.90, 0.05)
    """Point the camera looks at in the home configuration (world, m)."""
    pedestal_size: tuple[float, float] = (0.18, 0.18)
    """Footprint (x, y) of the pedestal under the robot base (m)."""

    def validate(self) -> None:
        if self.home_position == self.home_target:
            raise ValueError(f"robot.home_position={self.home_position}: must differ from target")
        if min(self.pedestal_size) <= 0:
            raise ValueError(f"robot.pedestal_size={self.pedestal_size}: must be > 0")


@dataclass
class Stage:
    """What surrounds the shelf and the robot: the floor, and where the object slots that an
    env's scene leaves empty are parked (batched envs share one slot count)."""

    floor_size: Vec3 = (10.0, 10.0, 0.1)
    """Size of the floor's collision box for motion planning (m); its top is `shelf.floor_z`."""
    parked_at: tuple[float, float] = (3.0, 0.0)
    """(x, y) of the first parked block on the floor, far from robot and shelf (m)."""
    parked_spacing: float = 0.05
    """Parked blocks stand this far apart along x (m)."""
    parked_size: float = 0.02
    """Edge of a parked block (m)."""

    def validate(self) -> None:
        if min(self.floor_size) <= 0:
            raise ValueError(f"stage.floor_size={self.floor_size}: must be > 0")
        if not 0.0 < self.parked_size <= self.parked_spacing:
            raise ValueError(
                f"stage.parked_size={self.parked_size}, parked_spacing={self.parked_spacing}: "
                "need 0 < size <= spacing"
            )


@dataclass
class MotionConfig:
    """Arm motion planning: IK, joint ranges, path resolution and collision clearance."""

    margin: float = 0.01
    """Required clearance between the arm's spheres and any obstacle (m)."""
    max_joint_step: float = 0.05
    """Joint-space resolution of the path collision check (rad)."""
    max_waypoint_jump: float = 0.25
    """Largest joint change between neighbouring tool waypoints of a push (rad); a bigger one
    makes the plan 'discontinuous'."""
    waypoints: int = 8
    """Waypoints of a camera move's path; the PD controller tracks one per control step."""
    settle_tolerance: float = 1e-4
    """A move ends when every joint is this close to its goal (rad)..."""
    max_settle_steps: int = 30
    """... or after this many control steps holding the goal."""
    ik: Literal["analytic", "iterative"] = "analytic"
    """Closed-form IK (8 branches), or the reference: damped least squares from seeds."""
    num_seeds: int = 24
    """Iterative IK: seeds besides the current configuration."""
    seed_low: Joints = (0.3, -2.8, -2.8, -3.0, -3.0, -math.pi)
    """Iterative IK: lower corner of the box the seeds are drawn from (rad, one per joint;
    arm-forward configurations)."""
    seed_high: Joints = (2.8, -0.4, 2.8, 0.5, 3.0, math.pi)
    """Iterative IK: upper corner of the seed box (rad)."""
    shoulder_lift_limits: tuple[float, float] = (-math.pi, 0.0)
    """Planning range of the shoulder lift joint (rad): up to horizontal (0), so the arm never
    reaches under the board. The other joints keep the UR5's own ranges."""
    broad_phase: bool = True
    """Cull sphere tests by per-link bounding spheres first (exact; False is the reference)."""

    def validate(self) -> MotionConfig:
        if self.ik not in ("analytic", "iterative"):
            raise ValueError(f"motion.ik={self.ik!r}: allowed 'analytic', 'iterative'")
        for name in ("max_joint_step", "max_waypoint_jump", "settle_tolerance"):
            if getattr(self, name) <= 0:
                raise ValueError(f"motion.{name}={getattr(self, name)}: must be > 0")
        if self.margin < 0:
            raise ValueError(f"motion.margin={self.margin}: must be >= 0")
        if self.waypoints < 2 or self.max_settle_steps < 0 or self.num_seeds < 0:
            raise ValueError(
                f"motion.waypoints={self.waypoints}, max_settle_steps={self.max_settle_steps}, "
                f"num_seeds={self.num_seeds}: need waypoints >= 2, the others >= 0"
            )
        if any(lo > hi for lo, hi in zip(self.seed_low, self.seed_high)):
            raise ValueError(
                f"motion.seed_low={self.seed_low}, seed_high={self.seed_high}: need low <= high"
            )
        lo, hi = self.shoulder_lift_limits
        if not -math.pi <= lo < hi <= math.pi:
            raise ValueError(
                f"motion.shoulder_lift_limits={self.shoulder_lift_limits}: "
                "need -pi <= low < high <= pi"
            )
        return self


@dataclass
class ShelfTaskConfig:
    """Everything that defines a MEM shelf task instance."""

    shelf: ShelfGeometry = field(default_factory=ShelfGeometry)
    """The compartment and its fixed view set."""
    scene: SceneDistribution = field(default_factory=SceneDistribution)
    """How the objects of a scene are drawn."""
    camera: WristCamera = field(default_factory=WristCamera)
    """The wrist RGB-D camera."""
    splits: SeedSplits = field(default_factory=SeedSplits)
    """Train/val/test scene seeds."""
    physics: ObjectPhysics = field(default_factory=ObjectPhysics)
    """Contact material and the fall/tip thresholds."""
    render: RenderCamera = field(default_factory=RenderCamera)
    """The video camera."""
    robot: RobotSetup = field(default_factory=RobotSetup)
    """The robot's home view and pedestal."""
    stage: Stage = field(default_factory=Stage)
    """Floor and parked object slots."""
    motion: MotionConfig = field(default_factory=MotionConfig)
    """Arm motion planning."""
    push: PushConfig = field(default_factory=PushConfig)
    """Push tool, geometry and timing."""

    def validate(self) -> ShelfTaskConfig:
        """Check every section; raise ValueError naming the first bad field."""
        for section in (
            *(self.shelf, self.scene, self.camera, self.physics, self.splits),
            *(self.render, self.robot, self.stage, self.motion, self.push),
        ):
            section.validate()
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
