"""Shelf scene builder: the static shelf compartment, the robot pedestal, the floor and the
procedural objects of each parallel environment.

A ManiSkill `SceneBuilder` (`build` at reconfiguration, `initialize` at episode reset), kept
apart from the task like ManiSkill's TableSceneBuilder. The static geometry is defined
once (`static_boxes`) and used both to build SAPIEN actors and the planner's collision world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien
import torch
from mani_skill.utils.building.ground import build_ground
from mani_skill.utils.scene_builder.scene_builder import SceneBuilder
from mani_skill.utils.structs import Actor, Pose
from sapien.physx import PhysxMaterial

from mem_maniskill.envs.catalogue import Part
from mem_maniskill.envs.collision import BOX, CYLINDER, CollisionWorld
from mem_maniskill.envs.config import ShelfTaskConfig
from mem_maniskill.envs.layout import Placement
from mem_maniskill.resources import asset_path

WOOD = (0.62, 0.47, 0.32)
PEDESTAL = (0.35, 0.35, 0.38)
# SAPIEN builds cylinders along local x; this rotation stands them along z.
_X_TO_Z = sapien.Pose(q=[np.cos(np.pi / 4), 0.0, -np.sin(np.pi / 4), 0.0])
CYLINDER_MESH = asset_path("shapes", "cylinder.obj")
"""Collision shape of every cylinder part: a unit 32-sided prism along z, scaled per part.
SAPIEN's own cylinder collision shape crashes the process (a segfault inside its contact
code) for some scenes where a can rests against a box, so cans collide as PhysX convex
meshes; they are drawn as true cylinders."""


def add_part_collision(
    b: sapien.ActorBuilder, part: Part, density: float, material: PhysxMaterial
) -> None:
    """The collision shape of one object part about the object's origin (on its base): a box,
    or a cylinder as the `CYLINDER_MESH` prism."""
    offset = sapien.Pose(p=list(part.offset))
    if part.kind == "box":
        half = [s / 2 for s in part.size]
        b.add_box_collision(offset, half, material=material, density=density)
    else:
        r, hl = part.size[0] / 2, part.size[2] / 2
        b.add_convex_collision_from_file(
            str(CYLINDER_MESH), offset, [r, r, hl], material=material, density=density
        )


@dataclass(frozen=True)
class StaticBox:
    name: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    color: tuple[float, float, float]


def static_boxes(task: ShelfTaskConfig) -> list[StaticBox]:
    """Boards, walls and cabinet of the compartment, and the robot pedestal."""
    shelf = task.shelf
    t = shelf.thickness
    w, d, h = shelf.width, shelf.depth, shelf.clear_height
    y0, z0 = shelf.front_y, shelf.board_z
    yc = y0 + d / 2
    outer_w = w + 2 * t
    return [
        StaticBox("board", (0.0, yc, z0 - t / 2), (outer_w, d + t, t), WOOD),
        StaticBox("top_board", (0.0, yc, z0 + h + t / 2), (outer_w, d + t, t), WOOD),
        StaticBox("left_wall", (-(w + t) / 2, yc, z0 + h / 2), (t, d + t, h), WOOD),
        StaticBox("right_wall", ((w + t) / 2, yc, z0 + h / 2), (t, d + t, h), WOOD),
        StaticBox("back_wall", (0.0, y0 + d + t / 2, z0 + h / 2), (outer_w, t, h + 2 * t), WOOD),
        StaticBox(
            "cabinet",
            (0.0, yc, (shelf.floor_z + z0 - t) / 2),
            (outer_w, d + t, z0 - t - shelf.floor_z),
            WOOD,
        ),
        StaticBox(
            "pedestal",
            (0.0, 0.0, shelf.floor_z / 2 - 0.0005),
            (*task.robot.pedestal_size, -shelf.floor_z - 0.001),
            PEDESTAL,
        ),
    ]


def static_collision_world(
    task: ShelfTaskConfig, device: torch.device | str = "cpu"
) -> CollisionWorld:
    """The static boxes (and the floor) as a collision world."""
    size = task.stage.floor_size
    floor = StaticBox("floor", (0.0, 0.0, task.shelf.floor_z - size[2] / 2), size, (0, 0, 0))
    boxes = static_boxes(task) + [floor]
    pose = torch.eye(4).repeat(len(boxes), 1, 1)
    pose[:, :3, 3] = torch.tensor([b.center for b in boxes])
    return CollisionWorld(
        kind=torch.full((len(boxes),), BOX),
        pose=pose,
        size=torch.tensor([b.size for b in boxes]),
        group=torch.arange(len(boxes)),
        names=tuple(b.name for b in boxes),
    ).to(device)


def _yaw_pose(x: float, y: float, z: float, yaw: float) -> sapien.Pose:
    return sapien.Pose(p=[x, y, z], q=[np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


class ShelfSceneBuilder(SceneBuilder):
    """Builds the world of `MEM-Shelf-v1` into the scene of a ManiSkill env."""

    def __init__(self, env, task: ShelfTaskConfig):
        super().__init__(env, robot_init_qpos_noise=0.0)
        self.task = task
        self.shelf = task.shelf
        physics = task.physics
        self.material = PhysxMaterial(
            static_friction=physics.static_friction,
            dynamic_friction=physics.dynamic_friction,
            restitution=physics.restitution,
        )
        self.objects: list[Actor] = []
        """One merged actor per object slot; slot j of env i holds layouts[i][j]."""
        self.layouts: list[list[Placement]] = []
        self._active = torch.zeros((0, 0), dtype=torch.bool)  # `active_mask`, set by a build

    def build(self, layouts: list[list[Placement]]) -> None:
        """Static world and one object actor per slot, from one layout per env."""
        self.build_static()
        self.build_objects(layouts)
        self.scene_objects = {a.name: a for a in self.objects}
        self.movable_objects = dict(self.scene_objects)

    def initialize(self, env_idx: torch.Tensor) -> None:
        """Objects of the envs `env_idx` at their placements, at rest."""
        poses = self.placement_poses(env_idx.cpu()).to(self.env.device)
        n = len(env_idx)
        for j, actor in enumerate(self.objects):
            actor.set_pose(Pose.create_from_pq(poses[:, j, :3], poses[:, j, 3:]))
            actor.set_linear_velocity(torch.zeros(n, 3, device=self.env.device))
            actor.set_angular_velocity(torch.zeros(n, 3, device=self.env.device))

    def build_static(self) -> None:
        """Floor, pedestal and shelf (static actors with collision)."""
        build_ground(self.scene, altitude=self.shelf.floor_z)
        for box in static_boxes(self.task):
            b = self.scene.create_actor_builder()
            half = [s / 2 for s in box.size]
            b.add_box_collision(half_size=half, material=self.material)
            b.add_box_visual(
                half_size=half, material=sapien.render.RenderMaterial(base_color=[*box.color, 1])
            )
            b.initial_pose = sapien.Pose(p=box.center)
            b.build_static(name=box.name)

    def build_objects(self, layouts: list[list[Placement]]) -> None:
        """One dynamic actor per placement; slots beyond an env's layout hold a parked block."""
        self.layouts = layouts
        self.objects = []
        slots = max(len(lay) for lay in layouts)
        for j in range(slots):
            per_env = []
            for i, lay in enumerate(layouts):
                b = self.scene.create_actor_builder()
                if j < len(lay):
                    p = lay[j]
                    self._add_parts(b, p)
                    b.initial_pose = _yaw_pose(p.x, p.y, self.shelf.board_z + 1e-3, p.yaw)
                else:
                    half = self.task.stage.parked_size / 2
                    b.add_box_collision(half_size=[half] * 3, material=self.material)
                    b.initial_pose = self._parked_pose(j)
                b.set_scene_idxs([i])
                per_env.append(b.build(name=f"object_{j}_env_{i}"))
            merged = Actor.merge(per_env, name=f"object_{j}")
            self.objects.append(merged)
        self._active = torch.tensor([[j < len(lay) for j in range(slots)] for lay in layouts])

    def _add_parts(self, b: sapien.ActorBuilder, p: Placement) -> None:
        cls = p.shape
        color = sapien.render.RenderMaterial(base_color=[*cls.color, 1.0], roughness=0.6)
        for part in cls.parts:
            offset = sapien.Pose(p=list(part.offset))
            add_part_collision(b, part, cls.density, self.material)
            if part.kind == "box":
                b.add_box_visual(offset, [s / 2 for s in part.size], material=color)
            else:
                r, hl = part.size[0] / 2, part.size[2] / 2
                b.add_cylinder_visual(offset * _X_TO_Z, r, hl, material=color)

    def placement_poses(self, env_idx: torch.Tensor) -> torch.Tensor:
        """Initial raw poses [len(env_idx), slots, 7] (p, q wxyz) of the objects."""
        out = torch.zeros(len(env_idx), len(self.objects), 7)
        for k, i in enumerate(env_idx.tolist()):
            lay = self.layouts[i]
            for j in range(len(self.objects)):
                if j < len(lay):
                    p = lay[j]
                    pose = _yaw_pose(p.x, p.y, self.shelf.board_z + 1e-3, p.yaw)
                else:
                    pose = self._parked_pose(j)
                out[k, j, :3] = torch.tensor(pose.p)
                out[k, j, 3:] = torch.tensor(pose.q)
        return out

    def _parked_pose(self, slot: int) -> sapien.Pose:
        """Where the block of an empty slot rests on the floor, out of everything's way."""
        st = self.task.stage
        x, y = st.parked_at
        return sapien.Pose(
            p=[x + st.parked_spacing * slot, y, self.shelf.floor_z + st.parked_size / 2]
        )

    def active_mask(self) -> torch.Tensor:
        """[num_envs, slots] True where the slot holds a real object (made once per build: the
        env reads it at every control step)."""
        return self._active.clone()

    def part_table(self, env: int) -> list[tuple[int, int, str, tuple, tuple]]:
        """(slot, label, kind, size, offset) for every (scaled) part of every object of env
        `env`."""
        rows = []
        for j, p in enumerate(self.layouts[env]):
            for part in p.shape.parts:
                rows.append((j, p.label, part.kind, part.size, part.offset))
        return rows


def part_kind_id(kind: str) -> int:
    return CYLINDER if kind == "cylinder" else BOX
