"""The UR5 agent: example-robot-data's UR5 with a 2F-85-sized pusher and a wrist RGB-D camera.

The URDF is assembled at run time from the installed `example-robot-data` package (mesh
paths resolved to its share folder, nothing copied) plus `assets/robot/ur5_wrist_overlay.urdf`.
The SRDF's disabled self-collision pairs are applied to SAPIEN by hand (it cannot parse them).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import sapien
from mani_skill.agents.base_agent import BaseAgent, Keyframe
from mani_skill.agents.controllers import PDJointPosControllerConfig
from mani_skill.agents.registration import register_agent
from mani_skill.sensors.camera import CameraConfig

from mem_maniskill.envs.config import WristCamera
from mem_maniskill.fileio import write_text_atomic
from mem_maniskill.resources import asset_path

ARM_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
CAMERA_LINK = "camera_link"
WRIST_CAMERA = "wrist_camera"
"""Sensor name of the wrist RGB-D camera (obs["sensor_data"]["wrist_camera"])."""
PUSH_TIP = "push_tip"
# Links of the original URDF with no mass (ROS frames) that the overlay replaces.
_DROPPED_LINKS = {"world", "base", "ee_link", "tool0"}


@functools.lru_cache(maxsize=1)
def ur_description_dir() -> Path:
    """The UR description folder shipped by the `example-robot-data` PyPI package."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as e:
        raise RuntimeError("the PyPI package example-robot-data is not installed") from e
    share = Path(dist.locate_file("cmeel.prefix/share/example-robot-data"))
    d = share / "robots" / "ur_description"
    if not (d / "urdf" / "ur5_robot.urdf").is_file():
        raise RuntimeError(f"ur5_robot.urdf not found under {d}")
    return d


def _share_prefix() -> str:
    return str(ur_description_dir().parents[1]) + "/"


@functools.lru_cache(maxsize=1)
def ur5_urdf_text() -> str:
    """The merged URDF (UR5 + pusher + camera) as text, with absolute mesh paths."""
    tree = ET.parse(ur_description_dir() / "urdf" / "ur5_robot.urdf")
    root = tree.getroot()
    for el in list(root):
        if el.tag in ("gazebo", "transmission"):
            root.remove(el)
        elif el.tag == "link" and el.get("name") in _DROPPED_LINKS:
            root.remove(el)
        elif el.tag == "joint" and (
            el.find("parent").get("link") in _DROPPED_LINKS
            or el.find("child").get("link") in _DROPPED_LINKS
        ):
            root.remove(el)
    for mesh in root.iter("mesh"):
        mesh.set(
            "filename",
            mesh.get("filename").replace("package://example-robot-data/", _share_prefix()),
        )
    for el in ET.parse(asset_path("robot", "ur5_wrist_overlay.urdf")).getroot():
        root.append(el)
    root.set("name", "ur5_mem")
    return ET.tostring(root, encoding="unicode")


def ur5_urdf_path() -> str:
    """Write the merged URDF to a cache folder (atomically, keyed by content) and return it."""
    text = ur5_urdf_text()
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    cache = Path(os.environ.get("MEM_CACHE_DIR", Path.home() / ".cache" / "mem-maniskill"))
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"ur5_mem_{digest}.urdf"
    if not path.exists():
        write_text_atomic(path, text)
    return str(path)


@functools.lru_cache(maxsize=1)
def srdf_disabled_pairs() -> tuple[tuple[str, str], ...]:
    """Link pairs whose self-collision the UR5 SRDF disables."""
    root = ET.parse(ur_description_dir() / "srdf" / "ur5.srdf").getroot()
    return tuple((e.get("link1"), e.get("link2")) for e in root.iter("disable_collisions"))


# A camera-forward pose over the shelf; the task replaces it by an IK solution at reset.
REST_QPOS = np.array([1.5708, -1.9, 1.9, -1.57, -1.5708, 0.0], dtype=np.float32)


@register_agent()
class UR5Mem(BaseAgent):
    """UR5 (6 DOF) with a pusher and a wrist RGB-D camera; joint position control."""

    uid = "ur5_mem"
    fix_root_link = True
    disable_self_collisions = False
    keyframes = dict(rest=Keyframe(pose=sapien.Pose(), qpos=REST_QPOS))
    # Collision-group-2 bits 0..15 are used for the SRDF pairs below.
    _SRDF_BIT0 = 0
    camera_config: WristCamera = WristCamera()
    """Intrinsics of the wrist camera; a task sets its own before the sensors are built."""

    def __init__(self, *args, **kwargs):
        self.urdf_path = ur5_urdf_path()
        super().__init__(*args, **kwargs)

    @property
    def _controller_configs(self):
        joints = list(ARM_JOINTS)
        return dict(
            pd_joint_pos=PDJointPosControllerConfig(
                joints,
                None,
                None,
                stiffness=2e4,
                damping=2e3,
                force_limit=500,
                normalize_action=False,
            ),
            pd_joint_delta_pos=PDJointPosControllerConfig(
                joints,
                -0.1,
                0.1,
                stiffness=2e4,
                damping=2e3,
                force_limit=500,
                use_delta=True,
            ),
        )

    @property
    def _sensor_configs(self):
        cam = self.camera_config
        return [
            CameraConfig(
                WRIST_CAMERA,
                pose=sapien.Pose(),
                width=cam.width,
                height=cam.height,
                fov=math.radians(cam.fov_y_deg),
                near=cam.near,
                far=cam.far,
                mount=self.robot.links_map[CAMERA_LINK],
            )
        ]

    def _after_loading_articulation(self):
        links = self.robot.links_map
        for bit, (a, b) in enumerate(srdf_disabled_pairs()):
            if a in links and b in links:
                links[a].set_collision_group_bit(2, self._SRDF_BIT0 + bit, 1)
                links[b].set_collision_group_bit(2, self._SRDF_BIT0 + bit, 1)

    def _after_init(self):
        self.camera_link = self.robot.links_map[CAMERA_LINK]
