"""MEM-ShelfNBV-v1: next-best-view selection on the evidential belief as a ManiSkill task.

One step is one view: a 6D action in [-1, 1] (camera position in the box in front of the
shelf, look-at target in the box inside it, the Random-View baseline's space) is planned
with the mapping loop's planner (IK + collision-checked joint path) and executed
kinematically; the wrist camera renders, the evidence is fused and the shipped observation
CNABU updates the belief. Observation and reward are the paper's (`mem_maniskill.rl.
observation`). Objects never move in this task, so each episode's collision world and
ground truth are computed once. Batched over `num_envs` (CPU sim: one env per process; GPU
sim: N sub-scenes).

    env = gym.make("MEM-ShelfNBV-v1", reward="privileged", max_episode_steps=40)
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
from gymnasium.vector.utils import batch_space
from mani_skill.utils.registration import register

from mem_maniskill.cnabu.inference import load_observation_updater
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.envs.collision import CollisionWorld
from mem_maniskill.envs.shelf_env import MEMShelfEnv
from mem_maniskill.geometry.views import ViewSpace
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import Evidence, FusionConfig
from mem_maniskill.mapping.ground_truth import GroundTruth
from mem_maniskill.registration import MAX_EPISODE_STEPS
from mem_maniskill.rl.observation import (
    History,
    NBVObsConfig,
    NBVRewardConfig,
    evidence_heights,
    map_quality,
    mean_uncertainty,
    observation,
    observation_space,
    repeat_penalty,
    view_rewards,
)

ENV_ID = "MEM-ShelfNBV-v1"
DEFAULT_BUDGET = MAX_EPISODE_STEPS[ENV_ID]


@dataclass
class NBVConfig:
    """The NBV task on top of the shelf task: observation, reward, belief model, camera."""

    obs: NBVObsConfig = field(default_factory=NBVObsConfig)
    reward: NBVRewardConfig = field(default_factory=NBVRewardConfig)
    view_space: ViewSpace = field(default_factory=ViewSpace)
    obs_weights: Path | None = None
    """Observation CNABU (default: the shipped assets/weights/cnabu_obs.pt)."""
    camera_width: int = 160
    camera_height: int = 120
    """Low resolution with the task's field of view (speed; the grid is 1 cm)."""

    def validate(self) -> NBVConfig:
        self.obs.validate()
        self.reward.validate()
        return self


class MEMShelfNBVEnv(MEMShelfEnv):
    """
    **Task Description:**
    Map the cluttered shelf of MEM-Shelf-v1 by choosing camera views. Action: 6D in [-1, 1]
    (camera position and look-at target, rescaled to the view boxes); infeasible views
    (no IK, collision) leave the arm in place and are penalised. Observation: a Dict of
    uint8 top-down maps of the CNABU belief and the recent views (Table I of the paper).
    Reward: `reward="uncertainty"` (default) w1 (delta u_o + delta u_s) + w2 r_repeat,
    `reward="privileged"` w1 (delta occupancy mIoU + delta semantic mIoU) + w2 r_repeat.

    **Randomizations:**
    - the scene distribution of MEM-Shelf-v1 (one scene per seed, rebuilt every reset).

    **Success Conditions:**
    - none; an episode lasts the view budget (`max_episode_steps`, 40 by default).
    """

    SUPPORTED_REWARD_MODES = ("dense", "none")
    SUPPORTED_OBS_MODES = ("depth+segmentation",)
    """Only what the belief update needs is rendered (no colour pass)."""

    def __init__(
        self,
        *args: Any,
        nbv_config: NBVConfig | None = None,
        reward: str | None = None,
        obs_weights: str | os.PathLike | None = None,
        **kwargs: Any,
    ):
        cfg = nbv_config or NBVConfig()
        if reward is not None:
            cfg.reward.reward = reward
        if obs_weights is not None:
            cfg.obs_weights = Path(obs_weights)
        self.nbv = cfg.validate()
        kwargs.setdefault("camera_width", cfg.camera_width)
        kwargs.setdefault("camera_height", cfg.camera_height)
        self._updater = None
        super().__init__(*args, **kwargs)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (6,), dtype="float32")
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    # ------------------------------------------------------------------ spaces
    @property
    def single_observation_space(self) -> gym.spaces.Dict:
        return observation_space(self.grid.shape[:2], self.nbv.obs.history)

    # ------------------------------------------------------------------ episodes
    def reset(self, seed=None, options=None):
        """ManiSkill's reset; a seed also seeds the Gymnasium `np_random` (API contract)."""
        if isinstance(seed, int):
            gym.Env.reset(self, seed=seed)
        return super().reset(seed=seed, options=options)

    def _load_scene(self, options: dict):
        super()._load_scene(options)
        if self._updater is None:
            self._updater = load_observation_updater(self.nbv.obs_weights, str(self.device))
            self.grid = self._updater.grid
            cam = self.task_config.camera
            self._fusion = FusionConfig(near=cam.near, far=cam.far)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)
        n = self.num_envs
        if not hasattr(self, "belief") or len(env_idx) == n:
            self.belief = Belief.prior(self.grid, NUM_CLASSES, n, self.device)
            self.history = History.empty(n, self.grid.shape[:2], self.nbv.obs.history, self.device)
        else:
            prior = Belief.prior(self.grid, NUM_CLASSES, len(env_idx), self.device)
            self.belief.alpha[env_idx], self.belief.beta[env_idx] = prior.alpha, prior.beta
            self.belief.lam[env_idx] = prior.lam
            self.history.clear(env_idx)
        self._worlds: dict[int, CollisionWorld] = {}
        self._truths: dict[int, GroundTruth] = {}
        self._quality: torch.Tensor | None = None
        self._reward = torch.zeros(n, device=self.device)
        self._feasible = torch.ones(n, dtype=torch.bool, device=self.device)

    def _settle(self, env_idx: torch.Tensor, steps: int) -> None:
        """Physics settling moves the objects: the episode's caches start after it."""
        super()._settle(env_idx, steps)
        self._worlds.clear()
        self._truths.clear()
        self._quality = None

    def _move_camera_kinematic(self, position: torch.Tensor, target: torch.Tensor) -> list:
        """Plan each env's camera move (the mapping loop's IK + collision-checked path) and put
        the feasible ones at their goal at once: the path touches nothing, so the arm's motion
        along it changes no object, and training needs no control steps for it."""
        moves = [self.plan_camera_move(position[i], target[i], i) for i in range(self.num_envs)]
        robot = self.agent.robot
        q = robot.get_qpos().clone()
        for i, m in enumerate(moves):
            if m.feasible:
                q[i] = m.path[-1].to(self.device)
        self.agent.reset(q)
        robot.set_joint_drive_targets(q, joints=robot.get_active_joints())
        return moves

    def collision_world(self, env_index: int = 0) -> CollisionWorld:
        """The episode's collision world (objects do not move in this task: built once)."""
        if env_index not in self._worlds:
            self._worlds[env_index] = super().collision_world(env_index)
        return self._worlds[env_index]

    def ground_truths(self) -> list[GroundTruth]:
        """Each env's exact occupancy and semantics on the belief's grid (once per episode)."""
        for i in range(self.num_envs):
            if i not in self._truths:
                self._truths[i] = self.scene_ground_truth(self.grid, i)
        return [self._truths[i] for i in range(self.num_envs)]

    # ------------------------------------------------------------------ step
    def _step_action(self, action) -> torch.Tensor:
        """Plan and execute the views, render, fuse, update the belief, score the step."""
        a = torch.as_tensor(action, dtype=torch.float32, device=self.device).reshape(-1, 6)
        if a.shape[0] != self.num_envs:
            raise ValueError(f"action: need [{self.num_envs}, 6] (one view per env)")
        position, target = self.nbv.view_space.to_world(a.cpu(), self.task_config.shelf)
        moves = self._move_camera_kinematic(position, target)
        feasible = torch.tensor([m.feasible for m in moves], device=self.device)
        obs = super().get_obs(unflattened=True)
        evidence = self.observe(self.grid, self._fusion, self.device, obs)
        evidence = Evidence(
            evidence.occupied & feasible[:, None, None, None],
            evidence.free & feasible[:, None, None, None],
            torch.where(feasible[:, None, None], evidence.semantic, -1),
        )
        before = self._gain_state()
        new = self._updater.update(self.belief, evidence)
        keep = feasible[:, None, None, None]
        self.belief = Belief(
            torch.where(keep, new.alpha, self.belief.alpha),
            torch.where(keep, new.beta, self.belief.beta),
            torch.where(keep, new.lam, self.belief.lam),
        )
        self._quality = None
        self.history.push(evidence_heights(evidence, feasible), a)
        self._reward = view_rewards(
            before,
            self._gain_state(),
            self._repeats(position, target, feasible),
            feasible,
            self.nbv.reward,
        )
        self._feasible = feasible
        return a

    def map_quality(self) -> torch.Tensor:
        """[B, 2] occupancy and semantic mIoU of the current belief (cached per step)."""
        if self._quality is None:
            self._quality = map_quality(self.belief, self.ground_truths()).to(self.device)
        return self._quality

    def _gain_state(self) -> torch.Tensor:
        if self.nbv.reward.reward == "privileged":
            return self.map_quality()
        return mean_uncertainty(self.belief)

    def _repeats(
        self, position: torch.Tensor, target: torch.Tensor, feasible: torch.Tensor
    ) -> torch.Tensor:
        """r_repeat of each env's view against its episode's earlier views; records it."""
        direction = target - position
        direction = direction / direction.norm(dim=-1, keepdim=True)
        out = torch.zeros(self.num_envs, device=self.device)
        for i in torch.nonzero(feasible).flatten().tolist():
            past = self.history.views[i]
            out[i] = repeat_penalty(position[i], direction[i], past, self.nbv.reward)
            past.append((position[i], direction[i]))
        return out

    # ------------------------------------------------------------------ obs / reward / info
    def get_obs(self, info: dict | None = None, unflattened: bool = False):
        """The NBV observation dict of the current belief and history (batched tensors)."""
        return observation(self.belief, self.history, self.nbv.obs)

    def evaluate(self) -> dict:
        info = super().evaluate()
        quality = self.map_quality()
        info.update(feasible=self._feasible, occ_miou=quality[:, 0], sem_miou=quality[:, 1])
        return info

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        return self._reward


register(ENV_ID, MEMShelfNBVEnv, max_episode_steps=DEFAULT_BUDGET)
"""ManiSkill's registry; the gymnasium ID is registered lazily by `import mem_maniskill`."""
