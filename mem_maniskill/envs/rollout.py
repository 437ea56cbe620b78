"""The push rolled out on the map: the post-push belief of a robot that simulates what it
believes, reading no simulator state of the scene.

The map's objects (`mapping.topdown.instance_boxes`: each object instance of the belief as an
upright box of its label; with `shapes="class"` the catalogue shape of the label scaled to
that box, `class_shape`) are built in a physics scene of their own, with the shelf's boards
and walls (`shelf_scene.static_boxes`), the task's contact material and each class's density.
The gripper body is a kinematic box that follows the executed push's tool path: in through the
front at the push's heading, the stroke, the back-off, and out the way it came, at the push
speed. A box's motion is where it rests after that against where it rests after the same time
with the tool held outside the shelf (`rollout_motions`). An ensemble (`rollout_ensemble`: the
nominal rollout and members with the boxes jittered) says which motions the map can claim:
an object every member puts in the same place is carried there
(`mapping.post_push.true_motion_belief`, the transfer the privileged oracle uses, here with
the map's objects and the rollout's motions), the columns of one the members disagree about
go back to the prior, the rest of the map stays as it was (`rollout_post_push_belief`).
`rollout_falls` says whether a push makes an object fall, tip or come to the front edge in
the rollouts the veto checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import sapien
import torch

from mem_maniskill.envs.catalogue import ObjectClass, object_class
from mem_maniskill.envs.config import PHYSICS_HZ, ShelfTaskConfig
from mem_maniskill.envs.shelf_scene import add_part_collision, static_boxes
from mem_maniskill.geometry.push import PushConfig, tool_corners
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import Primitives
from mem_maniskill.mapping.post_push import (
    PostPushGate,
    changed_columns,
    gated_belief,
    true_motion_belief,
)
from mem_maniskill.mapping.swept import SweptVolume
from mem_maniskill.mapping.topdown import instance_boxes


@dataclass(frozen=True)
class PushRollout:
    """Settings of the rollout (`post_push_belief="rollout"`, `rollout_veto`). `shrink`,
    `agree` and `soften` were chosen on 80 validation pushes by the map after the two views
    that follow each (`mem eval-push-model --data`) and on the validation episodes of
    `tasks/benchmark/val_push.yaml`."""

    sim_freq: int = PHYSICS_HZ
    """Physics steps per second (the task's rate)."""
    shrink: float = 0.0125
    """Each box is simulated this much smaller on every side than the map's span of its
    columns (m): the map draws objects fatter than they are (a label's columns bleed into
    their neighbours'), and neighbours drawn touching would shove each other along."""
    depenetration_speed: float = 0.05
    """Most speed at which PhysX separates boxes the map draws overlapping (m/s): they part
    gently while settling instead of flying apart."""
    settle_s: float = 0.3
    """Simulated seconds before the push (the boxes come to rest; motions are measured from
    there) and after it."""
    occupied_threshold: float = 0.5
    """A column holds an object where its occupancy probability exceeds this."""
    min_cells: int = 4
    """Object instances of fewer columns are left where they are."""
    members: int = 4
    """Rollouts per push: the nominal one and members - 1 with the boxes jittered."""
    jitter: float = 0.005
    """Std of the jittered members' box centres, per axis (m)."""
    jitter_yaw_deg: float = 5.0
    """Std of their yaws (deg)."""
    agree: float = 0.035
    """An object is carried only where every member puts its centre within this of the
    nominal rollout's (m); the columns of one that moves with the members further apart go
    back to the prior."""
    min_shift: float = 0.005
    """Objects whose centre the nominal rollout moves less than this count as unmoved (m)."""
    soften: float = 0.9
    """In the columns a carried object left or arrived at, only 1 - this of the evidence is
    kept (the labels stay; the views after the push decide)."""
    seed: int = 0
    """Seed of the members' jitter."""
    shapes: Literal["box", "class"] = "box"
    """What each map object is simulated as: `box`, the upright box of its columns (less
    `shrink`); `class`, the catalogue shape of its label (box, can, or body and neck:
    `class_shape`, with the task's collision shapes), scaled to the box's extents less
    `class_fat` within the task's scale ranges (`shrink` unused)."""
    class_fat: float = 0.01
    """How much wider and deeper the map draws an object than it is (m): the median excess of
    the map's box extents over the true footprints (1.1 cm along, 0.8 cm across; 506 objects
    of 24 validation scenes after 12 views)."""
    veto_margin: float = 0.02
    """The veto (`rollout_falls`) also counts an object that moves and ends with its centre
    within this of the board's open front edge as falling (m): the map draws front objects
    a little deeper than they stand, so a push that brings one to the lip in the rollout
    may bring it over the lip in the scene."""
    veto_members: int = 4
    """Rollouts the veto checks: the nominal one, then the ensemble's jittered members.
    `veto_margin` and `veto_members` were chosen on executed pushes of validation scenes
    (`mem eval-veto`)."""

    def validate(self, prefix: str = "post_push_rollout.") -> None:
        if self.sim_freq < 10:
            raise ValueError(f"{prefix}sim_freq={self.sim_freq}: must be >= 10")
        if not 0.0 <= self.shrink < 0.05:
            raise ValueError(f"{prefix}shrink={self.shrink}: allowed [0, 0.05) m")
        if not 0.0 <= self.soften <= 1.0:
            raise ValueError(f"{prefix}soften={self.soften}: allowed [0, 1]")
        if self.members < 1:
            raise ValueError(f"{prefix}members={self.members}: must be >= 1")
        if self.jitter < 0 or self.jitter_yaw_deg < 0:
            raise ValueError(
                f"{prefix}jitter={self.jitter}, jitter_yaw_deg={self.jitter_yaw_deg}: must be >= 0"
            )
        if self.agree <= 0 or self.min_shift < 0:
            raise ValueError(
                f"{prefix}agree={self.agree}, min_shift={self.min_shift}: need agree > 0, "
                "min_shift >= 0"
            )
        if self.depenetration_speed <= 0:
            raise ValueError(f"{prefix}depenetration_speed={self.depenetration_speed}: must be > 0")
        if self.settle_s < 0:
            raise ValueError(f"{prefix}settle_s={self.settle_s}: must be >= 0")
        if not 0.0 < self.occupied_threshold < 1.0:
            raise ValueError(
                f"{prefix}occupied_threshold={self.occupied_threshold}: allowed (0, 1)"
            )
        if self.min_cells < 1:
            raise ValueError(f"{prefix}min_cells={self.min_cells}: must be >= 1")
        if self.shapes not in ("box", "class"):
            raise ValueError(f"{prefix}shapes={self.shapes!r}: allowed 'box', 'class'")
        if not 0.0 <= self.class_fat < 0.05:
            raise ValueError(f"{prefix}class_fat={self.class_fat}: allowed [0, 0.05) m")
        if not 0.0 <= self.veto_margin < 0.1:
            raise ValueError(f"{prefix}veto_margin={self.veto_margin}: allowed [0, 0.1) m")
        if not 1 <= self.veto_members <= self.members:
            raise ValueError(
                f"{prefix}veto_members={self.veto_members}: allowed 1..members ({self.members})"
            )


def map_boxes(belief: Belief, grid: GridSpec, cfg: PushRollout = PushRollout()) -> Primitives:
    """The objects of batch element 0 of `belief` that a rollout simulates
    (`instance_boxes` at the rollout's `occupied_threshold` and `min_cells`)."""
    return instance_boxes(belief, grid, 0, cfg.occupied_threshold, cfg.min_cells)


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _dense(corners: np.ndarray, step: float) -> np.ndarray:
    """Points `step` apart along the polyline `corners`."""
    out = [corners[:1]]
    for a, b in zip(corners[:-1], corners[1:]):
        n = max(1, int(math.ceil(float(np.linalg.norm(b - a)) / step)))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


def class_shape(label: int, size: torch.Tensor, task: ShelfTaskConfig, fat: float) -> ObjectClass:
    """The catalogue shape of class `label` scaled to a map box of full extents `size` [3]
    (its x along the long axis of the object's columns, as the catalogue's footprints have
    their long side along x): each footprint axis by the box's extent less `fat` over the
    class's, the height by the box's over the class's, clipped to the task's scale ranges."""
    cls = object_class(label)
    (fx, fy), (lo, hi) = cls.footprint, task.scene.scale_xy
    if fy > fx:
        raise ValueError(f"class {cls.name}: footprint {fx} x {fy} m must be longest along x")
    along = float(np.clip((float(size[0]) - fat) / fx, lo, hi))
    across = float(np.clip((float(size[1]) - fat) / fy, lo, hi))
    up = float(np.clip(float(size[2]) / cls.height, *task.scene.scale_z))
    return cls.scaled((along, across, up))


class _Scene:
    """The rollout's physics scene: shelf, the map's boxes and the kinematic gripper body."""

    def __init__(self, task: ShelfTaskConfig, boxes: Primitives, cfg: PushRollout):
        self.scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
        self.scene.set_timestep(1.0 / cfg.sim_freq)
        self.freq = cfg.sim_freq
        self.task = task
        ph = task.physics
        self.material = sapien.physx.PhysxMaterial(
            ph.static_friction, ph.dynamic_friction, ph.restitution
        )
        for box in static_boxes(task):
            b = self.scene.create_actor_builder()
            b.add_box_collision(half_size=[v / 2 for v in box.size], material=self.material)
            b.set_initial_pose(sapien.Pose(p=list(box.center)))
            b.build_static(name=box.name)
        self.objects = [self._object(boxes, r, cfg) for r in range(len(boxes))]

    def _object(self, boxes: Primitives, r: int, cfg: PushRollout) -> sapien.Entity:
        pose = boxes.pose[r].numpy()
        yaw = math.atan2(pose[1, 0], pose[0, 0])
        b = self.scene.create_actor_builder()
        add = self._add_class_shape if cfg.shapes == "class" else self._add_box
        drop = add(b, boxes, r, cfg)
        origin = pose[:3, 3] + [0, 0, 1e-3 - drop]
        b.set_initial_pose(sapien.Pose(p=origin.tolist(), q=_yaw_quat(yaw)))
        entity = b.build(name=f"map_object_{r}")
        body = entity.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        body.max_depenetration_velocity = cfg.depenetration_speed
        return entity

    def _add_box(self, b, boxes: Primitives, r: int, cfg: PushRollout) -> float:
        """The box less `cfg.shrink` about the actor's origin, its centre; returns 0 (how far
        below the box's centre that origin is, as `_add_class_shape`)."""
        half = np.maximum(boxes.size[r].numpy() / 2 - cfg.shrink, 0.002)
        half[2] = max(float(boxes.size[r, 2]) / 2 - cfg.shrink / 2, 0.002)
        density = object_class(int(boxes.label[r])).density
        b.add_box_collision(half_size=half.tolist(), material=self.material, density=density)
        return 0.0

    def _add_class_shape(self, b, boxes: Primitives, r: int, cfg: PushRollout) -> float:
        """The class's parts (`class_shape`, collision shapes as the task builds them) about
        the actor's origin at their base; returns how far below the box's centre that origin
        is (the box's bottom)."""
        shape = class_shape(int(boxes.label[r]), boxes.size[r], self.task, cfg.class_fat)
        for part in shape.parts:
            add_part_collision(b, part, shape.density, self.material)
        return float(boxes.size[r, 2]) / 2

    def tool(self, swept: SweptVolume, push: PushConfig) -> sapien.Entity:
        """The gripper body as a kinematic box; its pose is the tool point's (x, y) at z = 0
        (the body spans `swept.z`)."""
        back, ahead = -push.tool_back, push.tool_ahead
        r, lf = push.body_across(swept.roll)
        z0, z1 = swept.z
        b = self.scene.create_actor_builder()
        offset = sapien.Pose(p=[(back + ahead) / 2, (r + lf) / 2, (z0 + z1) / 2])
        half = [(ahead - back) / 2, (lf - r) / 2, (z1 - z0) / 2]
        b.add_box_collision(offset, half_size=half, material=self.material)
        return b.build_kinematic(name="tool")

    def poses(self) -> torch.Tensor:
        """[N, 4, 4] world poses of the map's boxes."""
        if not self.objects:
            return torch.zeros(0, 4, 4)
        mats = np.stack([o.pose.to_transformation_matrix() for o in self.objects])
        return torch.tensor(mats, dtype=torch.float64)

    def run(self, seconds: float) -> None:
        """Step the physics for `seconds` of simulated time."""
        for _ in range(int(round(seconds * self.freq))):
            self.scene.step()


def _rest_poses(
    boxes: Primitives,
    path: np.ndarray,
    swept: SweptVolume,
    task: ShelfTaskConfig,
    push: PushConfig,
    cfg: PushRollout,
) -> torch.Tensor:
    """[N, 4, 4] where the boxes rest after settling, the tool following `path` [T, 2] one
    point per physics step (a path of one point: the tool stays there), and settling again."""
    sim = _Scene(task, boxes, cfg)
    tool = sim.tool(swept, push)
    body = tool.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    q = _yaw_quat(swept.heading)
    tool.set_pose(sapien.Pose(p=[*path[0], 0.0], q=q))
    body.kinematic_target = tool.pose
    sim.run(cfg.settle_s)
    for p in path[1:]:
        body.kinematic_target = sapien.Pose(p=[float(p[0]), float(p[1]), 0.0], q=q)
        sim.scene.step()
    sim.run(cfg.settle_s)
    return sim.poses()


def rollout_motions(
    boxes: Primitives,
    swept: SweptVolume,
    task: ShelfTaskConfig,
    push: PushConfig,
    cfg: PushRollout = PushRollout(),
) -> torch.Tensor:
    """[N + 1, 4, 4] each box's (instance id's) rigid motion due to the push, row 0 the
    identity (the layout of `mapping.post_push.object_motions`): where it rests after the
    rollout against where it rests after the same time with the tool held outside the shelf
    (the same deterministic physics), so that boxes the map draws overlapping, which part as
    they settle, do not count as pushed."""
    corners = tool_corners(swept.start, swept.end, swept.heading, push, task.shelf)
    path = _dense(corners, push.speed / cfg.sim_freq)
    pushed = _rest_poses(boxes, path, swept, task, push, cfg)
    still = _rest_poses(boxes, np.repeat(path[:1], len(path), axis=0), swept, task, push, cfg)
    out = torch.eye(4, dtype=torch.float64).repeat(len(boxes) + 1, 1, 1)
    if len(boxes):
        out[boxes.instance] = pushed @ torch.linalg.inv(still)
    return out.float()


def _jittered(boxes: Primitives, rng: np.random.RandomState, cfg: PushRollout) -> Primitives:
    """The boxes with their centres moved by a planar normal offset (std `cfg.jitter`) and
    their yaws by one of std `cfg.jitter_yaw_deg`: the map's uncertainty about where they
    stand."""
    n = len(boxes)
    pose = boxes.pose.clone()
    pose[:, :2, 3] += torch.from_numpy(rng.normal(0.0, cfg.jitter, (n, 2))).float()
    yaw = torch.from_numpy(np.radians(rng.normal(0.0, cfg.jitter_yaw_deg, n))).float()
    c, s = torch.cos(yaw), torch.sin(yaw)
    turn = torch.eye(4).repeat(n, 1, 1)
    turn[:, 0, 0], turn[:, 0, 1], turn[:, 1, 0], turn[:, 1, 1] = c, -s, s, c
    pose[:, :3, :3] = turn[:, :3, :3] @ pose[:, :3, :3]
    return Primitives(boxes.kind, pose, boxes.size, boxes.label, boxes.instance)


def _centres_after(boxes: Primitives, motions: torch.Tensor) -> torch.Tensor:
    """[N, 3] where each box's centre goes under its motion."""
    m = motions[boxes.instance].double()
    c = boxes.pose[:, :3, 3].double()
    return ((m[:, :3, :3] @ c[..., None])[..., 0] + m[:, :3, 3]).float()


@dataclass
class RolloutOutcome:
    """The ensemble's prediction of a push on the map's boxes."""

    boxes: Primitives
    motions: torch.Tensor
    """[N + 1, 4, 4] the nominal rollout's motions (`rollout_motions`)."""
    shift: torch.Tensor
    """[N] how far each box's centre moves in the nominal rollout (m)."""
    spread: torch.Tensor
    """[N] the farthest any other member puts that centre from the nominal one (m)."""

    def motions_of(self, keep: torch.Tensor) -> torch.Tensor:
        """[N + 1, 4, 4] the nominal motions of the boxes where `keep` [N] is true, the
        identity for the others."""
        out = torch.eye(4).repeat(len(self.motions), 1, 1)
        ids = self.boxes.instance[keep]
        out[ids] = self.motions[ids]
        return out

    def agreed(self, cfg: PushRollout) -> torch.Tensor:
        """[N] the boxes that move (by more than `cfg.min_shift`) and on whose place the
        members agree (within `cfg.agree`)."""
        return (self.shift > cfg.min_shift) & (self.spread <= cfg.agree)

    def disputed(self, cfg: PushRollout) -> torch.Tensor:
        """[N] the boxes that move and on whose place the members disagree."""
        return (self.shift > cfg.min_shift) & (self.spread > cfg.agree)


def rollout_ensemble(
    boxes: Primitives,
    swept: SweptVolume,
    task: ShelfTaskConfig,
    push: PushConfig,
    cfg: PushRollout = PushRollout(),
) -> RolloutOutcome:
    """The nominal rollout and `cfg.members` - 1 more with the boxes jittered (`_jittered`,
    a fixed random stream: the same map and push give the same outcome)."""
    motions, *members = member_motions(boxes, swept, task, push, cfg, cfg.members)
    nominal = _centres_after(boxes, motions)
    spread = torch.zeros(len(boxes))
    for member in members:
        spread = torch.maximum(spread, (_centres_after(boxes, member) - nominal).norm(dim=-1))
    shift = (nominal - boxes.pose[:, :3, 3]).norm(dim=-1)
    return RolloutOutcome(boxes, motions, shift, spread)


def rollout_falls(
    boxes: Primitives,
    swept: SweptVolume,
    task: ShelfTaskConfig,
    push: PushConfig,
    cfg: PushRollout = PushRollout(),
) -> torch.Tensor:
    """[N] bool: the boxes that fall in any of the first `cfg.veto_members` rollouts (the
    nominal one, then the ensemble's jittered members; `vetoed_by`)."""
    motions = member_motions(boxes, swept, task, push, cfg, cfg.veto_members)
    return vetoed_by(boxes, motions, task, cfg)


def vetoed_by(
    boxes: Primitives, motions: list[torch.Tensor], task: ShelfTaskConfig, cfg: PushRollout
) -> torch.Tensor:
    """[N] bool: the boxes that fall (`_falls_under`) in any of the first `cfg.veto_members`
    of the rollouts `motions` (`member_motions`): the veto's rule on rollouts already run."""
    falls = torch.zeros(len(boxes), dtype=torch.bool)
    for m in motions[: cfg.veto_members]:
        falls |= _falls_under(boxes, m, task, cfg)
    return falls


def member_motions(
    boxes: Primitives,
    swept: SweptVolume,
    task: ShelfTaskConfig,
    push: PushConfig,
    cfg: PushRollout,
    count: int,
) -> list[torch.Tensor]:
    """The motions ([N + 1, 4, 4] each) of the nominal rollout and the first `count` - 1
    jittered members, in the ensemble's order (`rollout_ensemble`)."""
    rng = np.random.RandomState(cfg.seed)
    members = [boxes] + [_jittered(boxes, rng, cfg) for _ in range(count - 1)]
    return [rollout_motions(m, swept, task, push, cfg) for m in members]


def _falls_under(
    boxes: Primitives, motions: torch.Tensor, task: ShelfTaskConfig, cfg: PushRollout
) -> torch.Tensor:
    """[N] bool: the boxes one rollout's `motions` make fall for the veto: the centre leaves
    the board (`ShelfGeometry.off_board`) or drops `physics.fall_depth` below where it stood,
    the up axis tilts past `physics.tip_deg` (`ObjectPhysics.tipped`), or a box that moves
    (by more than `cfg.min_shift`) ends within `cfg.veto_margin` of the front edge."""
    start = boxes.pose[:, :3, 3]
    centre = _centres_after(boxes, motions)
    dropped = centre[:, 2] < start[:, 2] - task.physics.fall_depth
    up = motions[boxes.instance][:, 2, 2]
    moved = (centre - start).norm(dim=-1) > cfg.min_shift
    at_lip = moved & (centre[:, 1] < task.shelf.front_y + cfg.veto_margin)
    off = task.shelf.off_board(centre[:, 0], centre[:, 1])
    return off | dropped | task.physics.tipped(up) | at_lip


def rollout_post_push_belief(
    before: Belief,
    grid: GridSpec,
    swept: SweptVolume,
    task: ShelfTaskConfig,
    push: PushConfig,
    cfg: PushRollout = PushRollout(),
) -> Belief:
    """The map after a push from the map before it (`before`, batch element 0's objects for
    every element): the objects the ensemble agrees on carried by the nominal rollout's
    motion, their evidence softened by `cfg.soften` in the columns they left or arrived at;
    the columns a disputed object (it moves, the members disagree where to) leaves or would
    arrive at back at the uniform prior, for the views after the push to write; everything
    else exactly as it was."""
    boxes = map_boxes(before, grid, cfg)
    outcome = rollout_ensemble(boxes, swept, task, push, cfg)
    carried = true_motion_belief(before, grid, boxes, outcome.motions_of(outcome.agreed(cfg)))
    changed = changed_columns(before, carried)
    if cfg.soften > 0.0:
        soft = PostPushGate(low=0.0, high=1.0, soften=cfg.soften)
        carried = gated_belief(before, carried, changed.float(), changed, soft)
    disputed = outcome.disputed(cfg)
    if not disputed.any():
        return carried
    guess = true_motion_belief(before, grid, boxes, outcome.motions_of(disputed))
    return carried.with_columns_forgotten(changed_columns(before, guess) & ~changed)
