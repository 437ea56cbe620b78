"""UR5 kinematics in torch: forward kinematics, batched damped-least-squares IK, and a
sphere model of the arm for collision checks (batched, CPU or CUDA).

FK and Jacobians come from pytorch_kinematics on the same merged URDF SAPIEN loads, so the
camera pose computed here is the pose of the simulated camera link. The collision spheres
are fitted to the UR5's own collision meshes (and the pusher's boxes) at start-up.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import pytorch_kinematics as pk
import torch
import trimesh

from mem_maniskill.envs.ur5 import (
    ARM_JOINTS,
    CAMERA_LINK,
    PUSH_TIP,
    srdf_disabled_pairs,
    ur5_urdf_text,
)

LINKS = (
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
    "gripper",
)
"""Links with collision geometry, in chain order."""

END_LINKS = (CAMERA_LINK, PUSH_TIP)

JOINT_LIMITS = torch.tensor(
    [
        [-math.pi, math.pi],
        [-math.pi, 0.0],  # shoulder above horizontal: the arm never reaches under the board
        [-math.pi, math.pi],
        [-2 * math.pi, 2 * math.pi],
        [-2 * math.pi, 2 * math.pi],
        [-2 * math.pi, 2 * math.pi],
    ]
)
"""Joint ranges used for planning (rad): the wrists keep the UR5's full +-2 pi."""


def _wrap(q: torch.Tensor) -> torch.Tensor:
    return torch.remainder(q + math.pi, 2 * math.pi) - math.pi


def _rot_error(r_target: torch.Tensor, r_cur: torch.Tensor) -> torch.Tensor:
    """Axis-angle vector rotating r_cur onto r_target, in the base frame."""
    r = r_target @ r_cur.transpose(-1, -2)
    cos = ((r.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1 + 1e-7, 1 - 1e-7)
    angle = torch.acos(cos)
    axis = torch.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1
    )
    return axis * (angle / (2 * torch.sin(angle)).clamp(min=1e-7))[..., None]


@dataclass
class IKResult:
    """Per problem M and seed S: joint solution [M, S, 6], errors [M, S], converged [M, S]."""

    qpos: torch.Tensor
    pos_error: torch.Tensor
    rot_error: torch.Tensor
    converged: torch.Tensor


def _link_points(link: ET.Element) -> np.ndarray:
    """Points on a link's collision geometry, in the link frame."""
    pts = []
    for col in link.findall("collision"):
        origin = col.find("origin")
        xyz = np.array(
            [
                float(v)
                for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()
            ]
        )
        rpy = [
            float(v)
            for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()
        ]
        tf = trimesh.transformations.euler_matrix(*rpy, "sxyz")
        tf[:3, 3] = xyz
        geom = col.find("geometry")[0]
        if geom.tag == "mesh":
            mesh = trimesh.load(geom.get("filename"), force="mesh")
            # Vertices alone leave long flat faces uncovered: sample the surface too.
            p = np.concatenate(
                [mesh.vertices, trimesh.sample.sample_surface(mesh, 4000, seed=0)[0]]
            )
        elif geom.tag == "box":
            size = np.array([float(v) for v in geom.get("size").split()])
            g = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, 9)] * 3, indexing="ij"), -1)
            p = g.reshape(-1, 3) * size
        else:
            raise ValueError(f"unsupported collision geometry {geom.tag}")
        pts.append(p @ tf[:3, :3].T + tf[:3, 3])
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def fit_spheres(points: np.ndarray, cell: float = 0.04) -> tuple[np.ndarray, np.ndarray]:
    """Cover surface points with spheres: one enclosing sphere per occupied grid cell."""
    keys = np.floor(points / cell).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    centers, radii = [], []
    for k in range(inverse.max() + 1):
        sel = points[inverse.reshape(-1) == k]
        c = (sel.min(0) + sel.max(0)) / 2
        centers.append(c)
        radii.append(max(np.linalg.norm(sel - c, axis=1).max(), 0.005))
    return np.array(centers), np.array(radii)


@functools.lru_cache(maxsize=1)
def sphere_model() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Collision spheres of the arm in link frames: centres [S, 3], radii [S], link index [S]
    into LINKS. Fitted once per process (the same for every end link)."""
    root = ET.fromstring(ur5_urdf_text())
    links = {el.get("name"): el for el in root.findall("link")}
    centers, radii, owner = [], [], []
    for i, name in enumerate(LINKS):
        c, r = fit_spheres(_link_points(links[name]))
        centers.append(c)
        radii.append(r)
        owner += [i] * len(r)
    return np.concatenate(centers), np.concatenate(radii), np.array(owner)


class UR5Kinematics:
    """FK, IK and collision spheres of the UR5 + pusher + camera, on one torch device.

    `end_link` is the frame IK solves for: the camera (`camera_link`) or the pusher's tool
    point (`push_tip`).
    """

    def __init__(self, device: str | torch.device = "cpu", end_link: str = CAMERA_LINK):
        if end_link not in END_LINKS:
            raise ValueError(f"end_link={end_link!r}: allowed {END_LINKS}")
        self.device = torch.device(device)
        self.end_link = end_link
        text = ur5_urdf_text()
        self.chain = pk.build_serial_chain_from_urdf(
            text.encode(), end_link_name=end_link, root_link_name="base_link"
        ).to(device=self.device)
        names = self.chain.get_joint_parameter_names()
        if tuple(names) != ARM_JOINTS:
            raise RuntimeError(f"unexpected joint order {names}")
        self.limits = JOINT_LIMITS.to(self.device)
        centers, radii, owner = sphere_model()
        self.sphere_centers = torch.tensor(centers, dtype=torch.float32, device=self.device)
        self.sphere_radii = torch.tensor(radii, dtype=torch.float32, device=self.device)
        self.sphere_link = torch.tensor(owner, device=self.device)
        self._self_pairs = self._self_collision_pairs()

    def _self_collision_pairs(self) -> tuple[torch.Tensor, torch.Tensor]:
        disabled = {frozenset(p) for p in srdf_disabled_pairs()}
        # The pusher is rigid on wrist_3 and sits next to wrists 1-3 by design.
        disabled |= {
            frozenset(("gripper", w)) for w in ("wrist_1_link", "wrist_2_link", "wrist_3_link")
        }
        ok = torch.zeros(len(LINKS), len(LINKS), dtype=torch.bool)
        for i in range(len(LINKS)):
            for j in range(i + 2, len(LINKS)):
                ok[i, j] = frozenset((LINKS[i], LINKS[j])) not in disabled
        li = self.sphere_link.cpu()
        pair = ok[li[:, None], li[None, :]]
        a, b = torch.nonzero(pair, as_tuple=True)
        return a.to(self.device), b.to(self.device)

    def link_poses(self, q: torch.Tensor) -> torch.Tensor:
        """Base-frame poses [M, len(LINKS), 4, 4] of the collision links."""
        fk = self.chain.forward_kinematics(q.to(self.device).float(), end_only=False)
        return torch.stack([fk[n].get_matrix() for n in LINKS], dim=1)

    def end_pose(self, q: torch.Tensor) -> torch.Tensor:
        """Base-frame pose [M, 4, 4] of the end link (camera: SAPIEN camera convention)."""
        return self.chain.forward_kinematics(q.to(self.device).float()).get_matrix()

    def spheres(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Collision sphere centres [M, S, 3] in the base frame and radii [S]."""
        poses = self.link_poses(q)[:, self.sphere_link]  # [M, S, 4, 4]
        c = (poses[..., :3, :3] @ self.sphere_centers[None, :, :, None])[..., 0] + poses[..., :3, 3]
        return c, self.sphere_radii

    def self_collision(self, q: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
        """True [M] where two non-adjacent links (SRDF exclusions honoured) overlap."""
        c, r = self.spheres(q)
        a, b = self._self_pairs
        d = (c[:, a] - c[:, b]).norm(dim=-1) - r[a] - r[b]
        return (d < margin).any(dim=-1)

    def within_limits(self, q: torch.Tensor) -> torch.Tensor:
        return ((q >= self.limits[:, 0] - 1e-6) & (q <= self.limits[:, 1] + 1e-6)).all(dim=-1)

    def ik(
        self,
        target: torch.Tensor,
        seeds: torch.Tensor,
        iterations: int = 40,
        damping: float = 0.02,
        pos_tol: float = 1e-3,
        rot_tol: float = 1e-2,
    ) -> IKResult:
        """Damped least squares from every seed for every target pose.

        target: [M, 4, 4] base-frame end-link poses; seeds: [S, 6] or [M, S, 6].
        Solutions are wrapped to (-pi, pi]; check `within_limits` before use.
        """
        target = target.to(self.device).float()
        m = target.shape[0]
        seeds = seeds.to(self.device).float()
        if seeds.ndim == 2:
            seeds = seeds.expand(m, -1, -1)
        s = seeds.shape[1]
        q = seeds.reshape(m * s, 6).clone()
        tgt = target[:, None].expand(m, s, 4, 4).reshape(m * s, 4, 4)
        eye = torch.eye(6, device=self.device)
        for _ in range(iterations):
            j, cur = self.chain.jacobian(q, ret_eef_pose=True)
            cur = cur.get_matrix() if hasattr(cur, "get_matrix") else cur
            e_pos = tgt[:, :3, 3] - cur[:, :3, 3]
            e_rot = _rot_error(tgt[:, :3, :3], cur[:, :3, :3])
            err = torch.cat([e_pos, e_rot], dim=-1)
            done = (e_pos.norm(dim=-1) < pos_tol) & (e_rot.norm(dim=-1) < rot_tol)
            if bool(done.all()):
                break
            jjt = j @ j.transpose(1, 2) + damping**2 * eye
            dq = (j.transpose(1, 2) @ torch.linalg.solve(jjt, err[..., None]))[..., 0]
            dq = dq.clamp(-0.4, 0.4) * (~done)[:, None]
            q = _wrap(q + dq)
        cur = self.end_pose(q)
        e_pos = (tgt[:, :3, 3] - cur[:, :3, 3]).norm(dim=-1)
        e_rot = _rot_error(tgt[:, :3, :3], cur[:, :3, :3]).norm(dim=-1)
        conv = (e_pos < pos_tol) & (e_rot < rot_tol)
        return IKResult(q.view(m, s, 6), e_pos.view(m, s), e_rot.view(m, s), conv.view(m, s))


def ik_seeds(count: int = 24, device: str | torch.device = "cpu") -> torch.Tensor:
    """Deterministic IK seeds spread over arm-forward configurations, [count, 6]."""
    g = torch.Generator().manual_seed(0)
    lo = torch.tensor([0.3, -2.8, -2.8, -3.0, -3.0, -math.pi])
    hi = torch.tensor([2.8, -0.4, 2.8, 0.5, 3.0, math.pi])
    return (lo + (hi - lo) * torch.rand(count, 6, generator=g)).to(device)


@functools.lru_cache(maxsize=8)
def ur5_kinematics(device: str = "cpu", end_link: str = CAMERA_LINK) -> UR5Kinematics:
    """A shared kinematics model per device and end link (fitting the spheres takes a moment)."""
    return UR5Kinematics(device, end_link)
