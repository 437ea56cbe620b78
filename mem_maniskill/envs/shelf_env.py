"""MEM-Shelf-v1: a UR5 with a wrist RGB-D camera in front of a cluttered shelf compartment."""

from __future__ import annotations

import gc
import math
import os
from collections import OrderedDict
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import common, sapien_utils
from mani_skill.utils.registration import register
from mani_skill.utils.structs.types import GPUMemoryConfig, SimConfig

from mem_maniskill.envs import skills
from mem_maniskill.envs.catalogue import BACKGROUND_LABEL, IGNORE_LABEL
from mem_maniskill.envs.collision import CollisionWorld
from mem_maniskill.envs.config import CONTROL_HZ, PHYSICS_HZ, MotionConfig, ShelfTaskConfig
from mem_maniskill.envs.layout import Placement, sample_layout
from mem_maniskill.envs.motion import ArmMove, CollisionCheck, MotionPlanner
from mem_maniskill.envs.pushing import PushPlan, PushProblem, PushResult
from mem_maniskill.envs.shelf_scene import ShelfSceneBuilder, part_kind_id, static_collision_world
from mem_maniskill.envs.ur5 import CAMERA_LINK, WRIST_CAMERA, UR5Mem
from mem_maniskill.geometry.camera import look_at_pose
from mem_maniskill.geometry.push import PushConfig
from mem_maniskill.mapping.fusion import Evidence, FusionConfig, fuse
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import GroundTruth, Primitives, ground_truth
from mem_maniskill.mapping.observation import Observation
from mem_maniskill.registration import MAX_EPISODE_STEPS

CAMERA = WRIST_CAMERA
# OpenGL camera axes (x right, y up, z back) -> OpenCV (x right, y down, z forward).
_GL_TO_CV = torch.diag(torch.tensor([1.0, -1.0, -1.0, 1.0]))
_LAYOUT_MEMO = 16  # scene layouts kept per env (`ShelfEnv._sampled_layout`)


def _quat_to_matrix(raw_pose: torch.Tensor) -> torch.Tensor:
    """[..., 7] (p, q wxyz) -> [..., 4, 4]."""
    p, q = raw_pose[..., :3], raw_pose[..., 3:]
    w, x, y, z = q.unbind(-1)
    rot = torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)
    m = torch.eye(4, device=raw_pose.device).repeat(*q.shape[:-1], 1, 1)
    m[..., :3, :3], m[..., :3, 3] = rot, p
    return m


def _check_state_rows(key: str, value: Any, rows: int, width: int) -> None:
    """One entry of a state dict: [rows, width] (or [width] for one row) finite numbers whose
    pose quaternion (columns 3:7) is not zero; ValueError naming `key` otherwise."""
    try:
        t = torch.as_tensor(value, dtype=torch.float32)
    except (TypeError, ValueError, RuntimeError) as e:
        raise ValueError(f"{key}: expected numbers, got {type(value).__name__}") from e
    if t.ndim == 1 and rows == 1:
        t = t[None]
    if tuple(t.shape) != (rows, width):
        raise ValueError(f"{key}: expected shape ({rows}, {width}), got {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{key}: contains NaN or inf")
    if bool((t[:, 3:7].norm(dim=-1) < 1e-6).any()):
        raise ValueError(f"{key}: zero quaternion (columns 3:7)")


def _freeze_heap() -> None:
    """Once per process, after the first scene is built: collect, then move every object alive
    to the collector's permanent generation (`gc.freeze`). ManiSkill's reconfiguring reset
    runs `gc.collect()` (to release GPU memory), and scanning the modules, torch and the
    renderer each time was 0.24 s of a 0.45 s scene reset (measured); afterwards a reset's
    collection scans only what was made since, and still frees each old scene. A heap frozen
    already (by this or by the application) is left as it is."""
    if gc.get_freeze_count() == 0:
        gc.collect()
        gc.freeze()


class MEMShelfEnv(BaseEnv):
    """
    **Task Description:**
    Map a cluttered shelf compartment with a UR5 whose wrist carries an RGB-D camera and a
    pusher. The env is the world: the shelf (0.80 x 0.40 x 0.26 m, open front 0.70 m from the
    robot along +y), 15-30 procedural grocery objects of 14 classes, and the robot. High-level
    actions are methods: `move_camera(position, target)` plans and executes a collision-free
    camera move. `env.step` applies the robot's joint controller as in any ManiSkill task.
    Observations: rgb, depth and segmentation of `wrist_camera` with its intrinsics and
    extrinsics; `camera_frame()` returns them in the mapping layer's contract (metric depth,
    semantic class ids, OpenCV camera-to-world), `observe(grid, fusion)` fused on a grid.
    Ground truth: `object_primitives()`, on a grid `scene_ground_truth(grid)`.

    **Randomizations:**
    - per environment and seed (ManiSkill's batched episode RNG): which objects, how many
      (until 35-40 % of the board is covered), their positions and yaws; large items are
      biased to the front, small ones to the back; no initial overlap; settled by physics.

    **Success Conditions:**
    - none (a mapping task): `success` is always False; `fail` when an object fell, tipped
      over or left the board. Reward modes: `sparse` (-1 on fail, else 0) and `none`.

    Camera moves and pushes are skills (`envs.skills`, one method each here): they advance
    the env through `step` with absolute joint targets (`pd_joint_pos`), so `elapsed_steps`,
    TimeLimit and wrappers such as RecordEpisode see every control step (pass the wrapped env
    as `step_env`). The world's numbers, the planner's and the pusher's are the task spec's
    (`ShelfTaskConfig`, tasks/shelf.yaml); `motion_config` and `push_config` replace its
    `motion` and `push` sections.
    """

    SUPPORTED_ROBOTS = ["ur5_mem"]
    SUPPORTED_REWARD_MODES = ("sparse", "none")
    agent: UR5Mem

    def __init__(
        self,
        *args: Any,
        robot_uids: str = "ur5_mem",
        task_config: ShelfTaskConfig | str | os.PathLike | None = None,
        motion_config: MotionConfig | None = None,
        push_config: PushConfig | None = None,
        camera_width: int | None = None,
        camera_height: int | None = None,
        reconfiguration_freq: int | None = None,
        num_envs: int = 1,
        **kwargs: Any,
    ):
        if task_config is None:
            task_config = ShelfTaskConfig.default()
        elif not isinstance(task_config, ShelfTaskConfig):
            task_config = ShelfTaskConfig.from_yaml(task_config)
        if camera_width is not None:
            task_config.camera.width = int(camera_width)
        if camera_height is not None:
            task_config.camera.height = int(camera_height)
        if motion_config is not None:
            task_config = replace(task_config, motion=motion_config)
        if push_config is not None:
            task_config = replace(task_config, push=push_config)
        self.task_config = task_config.validate()
        self.motion_config = self.task_config.motion
        self.push_config = self.task_config.push
        if reconfiguration_freq is None:
            # Each seed defines which objects exist, so a new episode rebuilds the scene.
            reconfiguration_freq = 1
        super().__init__(
            *args,
            robot_uids=robot_uids,
            reconfiguration_freq=reconfiguration_freq,
            num_envs=num_envs,
            **kwargs,
        )

    # ------------------------------------------------------------------ configuration
    @property
    def _default_sim_config(self):
        return SimConfig(
            sim_freq=PHYSICS_HZ,
            control_freq=CONTROL_HZ,
            gpu_memory_config=GPUMemoryConfig(
                found_lost_pairs_capacity=2**25,
                max_rigid_patch_count=2**19,
                max_rigid_contact_count=2**21,
            ),
        )

    @property
    def _default_human_render_camera_configs(self):
        cam = self.task_config.render
        return CameraConfig(
            "render_camera",
            pose=sapien_utils.look_at(list(cam.position), list(cam.target)),
            width=cam.width,
            height=cam.height,
            fov=cam.fov_y,
            near=cam.near,
            far=cam.far,
        )

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose())  # the base is the world's origin
        self.agent.camera_config = self.task_config.camera  # the agent's wrist camera

    def _load_scene(self, options: dict):
        cfg = self.task_config
        if "layout" in options:
            layouts = self._given_layouts(options["layout"])
        else:
            layouts = [self._sampled_layout(i) for i in range(self.num_envs)]
        self.shelf_scene = ShelfSceneBuilder(self, cfg)
        self.shelf_scene.build(layouts)
        if not hasattr(self, "_planner"):  # scene-independent: built once, not per rebuild
            self._static_world = static_collision_world(cfg, self.device)
            self._planner = MotionPlanner(self.device, self.motion_config)

    def _sampled_layout(self, i: int) -> list[Placement]:
        """Sub-scene i's layout, drawn from its episode seed (ManiSkill seeds the episode RNG
        again after the scene is built, so nothing else reads the draws). The last
        `_LAYOUT_MEMO` layouts are kept: `restore_scene` rebuilds one scene many times, and
        drawing a layout costs about half of such a rebuild."""
        memo = self.__dict__.setdefault("_layout_memo", OrderedDict())
        seed = int(self._episode_seed[i])
        if seed not in memo:
            cfg = self.task_config
            memo[seed] = sample_layout(self._batched_episode_rng[i], cfg.shelf, cfg.scene)
        memo.move_to_end(seed)
        while len(memo) > _LAYOUT_MEMO:
            memo.popitem(last=False)
        return list(memo[seed])

    def _given_layouts(self, layout) -> list[list[Placement]]:
        """`reset(options={"layout": ...})`: placements for env 0, or one list per env."""
        if layout and isinstance(layout[0], Placement):
            layout = [layout]
        if len(layout) != self.num_envs or any(len(lay) == 0 for lay in layout):
            raise ValueError(
                f"options['layout']: need one non-empty list of Placement per env ({self.num_envs})"
            )
        sh = self.task_config.shelf
        for lay in layout:
            for p in lay:
                if not (abs(p.x) < sh.width / 2 and sh.front_y < p.y < sh.front_y + sh.depth):
                    raise ValueError(f"options['layout']: {p} is not on the board")
        return [list(lay) for lay in layout]

    def _after_reconfigure(self, options: dict):
        self._build_label_tables()

    def _build_label_tables(self) -> None:
        """Segmentation id -> semantic label / object instance, per env (see catalogue)."""
        max_id = max(self.segmentation_id_map) + 1
        label = torch.full((self.num_envs, max_id), BACKGROUND_LABEL, dtype=torch.long)
        instance = torch.zeros((self.num_envs, max_id), dtype=torch.long)
        for link in self.agent.robot.links:
            ids = link.per_scene_id.long().cpu()
            # One link object per env, or one shared by all envs.
            rows = torch.arange(self.num_envs) if len(ids) == self.num_envs else slice(None)
            label[rows, ids] = IGNORE_LABEL
        for j, actor in enumerate(self.shelf_scene.objects):
            # `build_objects` merges one actor per env in env order.
            for i, seg_id in enumerate(actor.per_scene_id.long().tolist()):
                lay = self.shelf_scene.layouts[i]
                if j < len(lay):
                    label[i, seg_id] = lay[j].label
                    instance[i, seg_id] = j + 1
        self._seg_label = label.to(self.device)
        self._seg_instance = instance.to(self.device)

    # ------------------------------------------------------------------ episodes
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            self.shelf_scene.initialize(env_idx)
            qpos = self.home_qpos().expand(len(env_idx), 6)
            self.agent.reset(qpos)
            robot = self.agent.robot
            robot.set_joint_drive_targets(qpos, joints=robot.get_active_joints())

    def reset(self, seed=None, options=None):
        """ManiSkill reset, then settle the placed objects of the reset envs before the first
        observation. `options["env_idx"]` resets only those envs (ManiSkill forbids that
        together with a scene rebuild, so partial resets need `reconfiguration_freq=0`)."""
        options = {} if options is None else options
        if seed is not None:  # gymnasium's np_random too: ManiSkill's reset leaves it unset
            gym.Env.reset(self, seed=int(seed if np.isscalar(seed) else seed[0]))
        _, info = super().reset(seed=seed, options=options)
        _freeze_heap()
        env_idx = torch.as_tensor(
            options.get("env_idx", range(self.num_envs)), dtype=torch.long
        ).cpu()
        self._settle(env_idx, self.task_config.scene.settle_steps)
        poses = self._object_raw_poses().clone()
        if not hasattr(self, "_initial_object_poses") or info["reconfigure"]:
            self._initial_object_poses = poses
        self._initial_object_poses[env_idx.to(self.device)] = poses[env_idx.to(self.device)]
        info = {"reconfigure": info["reconfigure"]} | self.get_info()
        obs = self.get_obs(info)
        self._last_obs = obs
        return obs, info

    def _settle(self, env_idx: torch.Tensor, steps: int) -> None:
        """Run `steps` physics steps (arm held by its drive targets) so the placed objects of
        `env_idx` come to rest. They run as ManiSkill's control steps without an action
        (`BaseEnv._step_action(None)`: its simulation-step hooks and, on the GPU, its fetch
        of the new state), but count no episode step and render nothing. Physics steps every
        env at once, so the other envs' states are put back."""
        per_control = self._sim_steps_per_control
        if steps % per_control:
            raise ValueError(
                f"scene.settle_steps={steps}: must be a multiple of the {per_control} physics "
                "steps per control step"
            )
        others = torch.tensor([i for i in range(self.num_envs) if i not in set(env_idx.tolist())])
        kept = self.get_state_dict() if len(others) else None
        for _ in range(steps // per_control):
            # Not `self._step_action`: a subclass's step may act (the NBV env takes views).
            BaseEnv._step_action(self, None)
        if kept is not None:
            rows = others.to(self.device)
            self.set_state_dict(common.index_dict_array(kept, rows), rows)

    def home_qpos(self) -> torch.Tensor:
        """Joint configuration [1, 6] of the home camera view (IK nearest the rest pose, cached)."""
        if not hasattr(self, "_home_qpos"):
            rest = torch.as_tensor(self.agent.keyframes["rest"].qpos, device=self.device)
            home = self.task_config.robot
            pose = look_at_pose(
                torch.tensor([home.home_position]), torch.tensor([home.home_target])
            )[0]
            candidates, reason = self._planner.ik_candidates(
                rest, pose.to(self.device), CAMERA_LINK
            )
            if len(candidates) == 0:
                raise RuntimeError(f"no IK solution for the home view ({reason})")
            self._home_qpos = candidates[:1]
        return self._home_qpos

    # ------------------------------------------------------------------ state queries
    def _object_raw_poses(self) -> torch.Tensor:
        """[B, slots, 7] current object poses. The CPU sim's entities are read directly: the
        same float32 values as `Actor.pose`, without building a `Pose` per actor, which took
        a fifth of a push's time (the poses are read at every control step)."""
        objects = self.shelf_scene.objects
        if self.scene.gpu_sim_enabled:
            return torch.stack([a.pose.raw_pose for a in objects], dim=1)
        raw = np.array(
            [[(*e.pose.p, *e.pose.q) for e in a._objs] for a in objects], dtype=np.float32
        )  # [slots, B, 7]
        return torch.from_numpy(raw).transpose(0, 1).to(self.device)

    def object_events(self) -> tuple[torch.Tensor, torch.Tensor]:
        """[B, slots] masks: objects off the board (fell or left it) and objects tipped over."""
        poses = self._object_raw_poses()
        active = self.shelf_scene.active_mask().to(self.device)
        sh, ph = self.task_config.shelf, self.task_config.physics
        # Tilt of the object's z axis from world z: 1 - 2(x^2 + y^2) is its z component.
        qx, qy = poses[..., 4], poses[..., 5]
        up_z = 1 - 2 * (qx * qx + qy * qy)
        x, y, z = poses[..., 0], poses[..., 1], poses[..., 2]
        fell = active & ((z < sh.board_z - ph.fall_depth) | sh.off_board(x, y))
        tipped = active & ~fell & ph.tipped(up_z)
        return fell, tipped

    def evaluate(self) -> dict:
        """`success` (never: a mapping task), `fail` (an object fell, tipped or left the
        board), `fell` (the same, kept for callers), `num_fallen` [B]."""
        fell, tipped = self.object_events()
        fallen = fell | tipped
        return {
            "success": torch.zeros_like(fallen[:, 0]),
            "fail": fallen.any(dim=1),
            "fell": fallen.any(dim=1),
            "num_fallen": fallen.sum(dim=1),
        }

    def compute_sparse_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        """-1 where an object fell or tipped over, else 0."""
        return -info["fail"].float()

    def _get_obs_extra(self, info: dict) -> dict:
        """State obs modes: camera pose and the object poses, padded to `max_objects` slots
        (zeros) so the observation space is the same for every scene."""
        if not (self.obs_mode in ("state", "state_dict") or self.obs_mode_struct.state):
            return {}
        slots = self.task_config.scene.max_objects
        poses = self._object_raw_poses() * self.shelf_scene.active_mask().to(self.device)[..., None]
        padded = torch.zeros(self.num_envs, slots, 7, device=self.device)
        padded[:, : min(slots, poses.shape[1])] = poses[:, :slots]
        return {
            "camera_pose": self.agent.camera_link.pose.raw_pose,
            "object_poses": padded.flatten(1),
        }

    def set_state_dict(self, state: dict, env_idx: torch.Tensor | None = None) -> None:
        """ManiSkill's `set_state_dict` (`state` as `get_state_dict()` gives it, rows for the
        envs `env_idx`, default all), once `check_state_dict` has accepted it: nothing is set
        from a state with a missing or unknown key, a wrong shape or a NaN."""
        self.check_state_dict(state, self.num_envs if env_idx is None else len(env_idx))
        super().set_state_dict(state, env_idx)

    def check_state_dict(self, state: dict, rows: int) -> None:
        """Raise ValueError naming the key unless `state` has exactly this scene's actors and
        articulations (the simulator's groups of `get_state_dict()`; a subclass checks what
        it adds), each [rows, D] (or [D] for one row) with this scene's D, finite values and
        non-zero quaternions."""
        if not isinstance(state, dict):
            raise ValueError(f"state: expected a dict like get_state_dict(), got {type(state)}")
        reference = super().get_state_dict()  # the simulator's groups (a task may add its own)
        unknown = set(state) - set(reference) - {"controller"}
        if unknown:
            raise ValueError(f"state: unknown key(s) {sorted(unknown)}, allowed {list(reference)}")
        for group, entries in reference.items():
            if group == "controller":
                continue
            given = state.get(group)
            if not isinstance(given, dict):
                raise ValueError(f"state[{group!r}]: missing (a dict of {len(entries)} states)")
            missing, extra = set(entries) - set(given), set(given) - set(entries)
            if missing or extra:
                raise ValueError(
                    f"state[{group!r}]: missing {sorted(missing)}, unknown {sorted(extra)}"
                )
            for name, ref in entries.items():
                _check_state_rows(f"state[{group!r}][{name!r}]", given[name], rows, ref.shape[-1])

    def step(self, action):
        """ManiSkill step; NaN/inf actions raise ValueError before any physics runs."""
        values = action.get("action") if isinstance(action, dict) else action
        if values is not None and not torch.as_tensor(values).isfinite().all():
            raise ValueError("action: contains NaN or inf")
        return super().step(action)

    def object_primitives(self, env_index: int = 0) -> dict[str, torch.Tensor]:
        """The current object parts of one env as arrays (the mapping layer's Primitives)."""
        raw = self._object_raw_poses()[env_index]
        rows = self.shelf_scene.part_table(env_index)
        obj = _quat_to_matrix(raw[[r[0] for r in rows]])
        offset = torch.eye(4, device=raw.device).repeat(len(rows), 1, 1)
        offset[:, :3, 3] = torch.tensor([r[4] for r in rows], device=raw.device)
        dev = raw.device
        return {
            "kind": torch.tensor([part_kind_id(r[2]) for r in rows], device=dev),
            "pose": obj @ offset,
            "size": torch.tensor([r[3] for r in rows], dtype=torch.float32, device=dev),
            "label": torch.tensor([r[1] for r in rows], device=dev),
            "instance": torch.tensor([r[0] + 1 for r in rows], device=dev),
        }

    def scene_ground_truth(self, grid: GridSpec, env_index: int = 0) -> GroundTruth:
        """Ground-truth maps of one env's current scene on `grid` (its object parts rasterised)."""
        return ground_truth(Primitives(**self.object_primitives(env_index)), grid)

    def scene_objects(self, env_index: int = 0) -> list[dict]:
        """Each object of one env: class name and id, position (m), yaw (rad), size (m, the
        instance's scaled footprint and height)."""
        raw = self._object_raw_poses()[env_index].cpu()
        out = []
        for j, p in enumerate(self.shelf_scene.layouts[env_index]):
            w, x, y, z = raw[j, 3:].tolist()
            yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
            fx, fy = p.shape.footprint
            out.append(
                {
                    "class_name": p.cls.name,
                    "class_id": p.label,
                    "position": [round(v, 4) for v in raw[j, :3].tolist()],
                    "yaw": round(yaw, 4),
                    "size": [round(fx, 4), round(fy, 4), round(p.shape.height, 4)],
                }
            )
        return out

    def object_displacement(self) -> torch.Tensor:
        """[B] summed planar displacement (m) of all objects since the episode started."""
        now = self._object_raw_poses()
        d = (now[..., :2] - self._initial_object_poses[..., :2]).norm(dim=-1)
        return (d * self.shelf_scene.active_mask().to(self.device)).sum(dim=1)

    def collision_world(self, env_index: int = 0) -> CollisionWorld:
        """Shelf, pedestal, floor and the current objects of one env, for motion planning."""
        prims = self.object_primitives(env_index)
        objects = CollisionWorld(
            kind=prims["kind"],
            pose=prims["pose"],
            size=prims["size"],
            group=torch.zeros_like(prims["kind"]),
            names=("object",),
        )
        return CollisionWorld.concat([self._static_world, objects])

    # ------------------------------------------------------------------ camera
    def observe(
        self, grid: GridSpec, fusion: FusionConfig, device: str = "cpu", obs: dict | None = None
    ) -> Evidence:
        """The evidence of the wrist camera's current frame (`camera_frame`) fused on `grid`:
        what one view adds to the belief."""
        return fuse(Observation.from_frame(self.camera_frame(obs), device), grid, fusion)

    def camera_frame(self, obs: dict | None = None) -> dict[str, torch.Tensor]:
        """Wrist camera frame in the mapping contract: depth [B,H,W] m, labels [B,H,W] class ids
        (-1 robot), instances [B,H,W], intrinsics [B,3,3], cam_to_world [B,4,4] (OpenCV), rgb
        (None in an obs mode without colour).

        From `obs` when it holds the camera's data (visual obs modes), else rendered now: in
        obs mode `none` the skills' control steps render nothing and views render only here.
        """
        if obs is not None and CAMERA in obs.get("sensor_data", {}):
            data, param = obs["sensor_data"][CAMERA], obs["sensor_param"][CAMERA]
        else:
            data, param = self._render_wrist_camera()
        depth = data["depth"][..., 0].float() / 1000.0
        seg = data["segmentation"][..., 0].long()
        seg = seg.clamp(0, self._seg_label.shape[1] - 1)
        labels = torch.gather(self._seg_label, 1, seg.flatten(1)).view_as(seg)
        instances = torch.gather(self._seg_instance, 1, seg.flatten(1)).view_as(seg)
        cam2world = param["cam2world_gl"].float() @ _GL_TO_CV.to(depth.device)
        return {
            "depth": depth,
            "labels": labels,
            "instances": instances,
            "intrinsics": param["intrinsic_cv"].float(),
            "cam_to_world": cam2world,
            "rgb": data.get("rgb"),  # None when the obs mode renders no colour
        }

    def _render_wrist_camera(self) -> tuple[dict, dict]:
        """Render rgb, depth and segmentation of the wrist camera in any obs mode."""
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        cam = self.scene.sensors[CAMERA]
        cam.capture()
        data = cam.get_obs(rgb=True, depth=True, segmentation=True, position=False)
        return data, cam.get_params()

    # ------------------------------------------------------------------ skills
    def plan_camera_move(
        self, position, target, env_index: int = 0, check: CollisionCheck = "path"
    ) -> ArmMove:
        """Plan (not execute) a camera move of env `env_index` (`skills.plan_camera_move`)."""
        return skills.plan_camera_move(self, position, target, env_index, check)

    def move_camera(
        self, position, target, on_waypoint=None, step_env: gym.Env | None = None
    ) -> list[ArmMove]:
        """Plan and execute camera moves for all envs (`skills.move_camera`)."""
        return skills.move_camera(self, position, target, on_waypoint, step_env)

    def push_problem(self, env_index: int = 0, roll: int = 0) -> PushProblem:
        """Env `env_index`'s push-planning problem in its current state (`skills.push_problem`)."""
        return skills.push_problem(self, env_index, roll)

    def plan_push(
        self, start, direction, length: float, env_index: int = 0, roll: int = 0
    ) -> PushPlan:
        """Plan (not execute) a push of env `env_index`: start (x, y), direction (x, y), length,
        tool roll (0: fingers side by side, 90: stacked)."""
        return self.plan_pushes([start], [direction], [length], env_index, roll)[0]

    def plan_pushes(
        self, start, direction, length, env_index: int = 0, roll: int = 0
    ) -> list[PushPlan]:
        """Plan (not execute) P candidate pushes of env `env_index` as one batch
        (`skills.plan_pushes`): each plan is `plan_push`'s."""
        return skills.plan_pushes(self, start, direction, length, env_index, roll)

    def push_feasible(
        self, start, direction, length: float, env_index: int = 0, roll: int = 0
    ) -> bool:
        """Whether `plan_push` finds the push feasible; a push it rejects as invalid input
        (ValueError: off the board, a zero direction, a length out of range) is infeasible."""
        return self.pushes_feasible([start], [direction], [length], env_index, roll)[0]

    def pushes_feasible(
        self, start, direction, length, env_index: int = 0, roll: int = 0
    ) -> list[bool]:
        """`push_feasible` of P candidates, the valid ones planned as one batch
        (`skills.pushes_feasible`)."""
        return skills.pushes_feasible(self, start, direction, length, env_index, roll)

    def execute_push(
        self,
        start,
        direction,
        length,
        on_step=None,
        roll: int = 0,
        step_env: gym.Env | None = None,
    ) -> list[PushResult]:
        """Plan and execute one push per env (`skills.execute_push`)."""
        return skills.execute_push(self, start, direction, length, on_step, roll, step_env)


register("MEM-Shelf-v1", MEMShelfEnv, max_episode_steps=MAX_EPISODE_STEPS["MEM-Shelf-v1"])
"""ManiSkill's registry (its tools look env IDs up there); the gymnasium ID is registered
lazily by `import mem_maniskill`."""


def make_shelf_env(
    num_envs: int = 1,
    obs_mode: str = "none",
    render_mode: str | None = None,
    sim_backend: str = "auto",
    **kwargs: Any,
) -> gym.Env:
    """`gym.make("MEM-Shelf-v1", ...)` with the backends this machine can run.

    sim_backend "auto": GPU physics when CUDA is available and num_envs > 1, else CPU.
    Rendering uses the CUDA renderer when a GPU is present, else the CPU (lavapipe) one.
    obs_mode "none": the skills' control steps render nothing and `camera_frame()` renders the
    wrist camera when a view is taken; a visual obs mode renders it at every control step.
    """
    cuda = torch.cuda.is_available()
    if sim_backend == "auto":
        sim_backend = "gpu" if cuda and num_envs > 1 else "cpu"
    return gym.make(
        "MEM-Shelf-v1",
        num_envs=num_envs,
        obs_mode=obs_mode,
        render_mode=render_mode,
        sim_backend=sim_backend,
        render_backend="gpu" if cuda else "cpu",
        **kwargs,
    )


def reset_scene(env: gym.Env, seed: int) -> None:
    """Reset to scene `seed`: every sub-scene of a batched env gets the same one."""
    n = env.unwrapped.num_envs
    env.reset(seed=[seed] * n if n > 1 else seed)


def restore_scene(env: gym.Env, seed: int, state: dict) -> None:
    """Put back a state of scene `seed` (`get_state_dict()`) in a freshly reset scene, so that
    what runs from it (a push candidate) does not depend on what ran before in this process."""
    reset_scene(env, seed)
    env.unwrapped.set_state_dict(state)
