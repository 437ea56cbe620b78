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
from mem_maniskill.envs.motion import CollisionCheck, check_collision_check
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
    camera_check: CollisionCheck = "path"
    """What a view's camera move is collision-checked at: "path" (exact, the mapping loop's
    planner; evaluation always uses it) or "goal" (the goal configuration only, a training
    mode: the arm is put at its goal kinematically, so only the feasibility verdict differs;
    `mem bench nbv-env` times both and reports the rate at which they disagree). A long
    run in "goal" mode learns views whose path hits the shelf: end it with "path"."""

    def validate(self) -> NBVConfig:
        self.obs.validate()
        self.reward.validate()
        check_collision_check(self.camera_check, "camera_check")
        return self


class MEMShelfNBVEnv(MEMShelfEnv):
    """
    **Task Description:**
    Map the cluttered shelf of MEM-Shelf-v1 by choosing camera views. Action: 6D in [-1, 1]
    (camera position and look-at target, rescaled to the view boxes); infeasible views
    (no IK, collision) leave the arm in place and are penalised. Observation (obs mode
    `state_dict`, the default): a Dict of uint8 top-down maps of the CNABU belief and the
    recent views (Table I of the paper); obs mode `state`: the same as one float vector
    (`gym.spaces.flatten` of the Dict). Reward (reward mode `dense`, or `normalized_dense`
    divided by the largest reward 2 w1): `reward="uncertainty"` (default) w1 (delta u_o +
    delta u_s) + w2 r_repeat, `reward="privileged"` w1 (delta occupancy mIoU + delta semantic
    mIoU) + w2 r_repeat.

    **Randomizations:**
    - the scene distribution of MEM-Shelf-v1 (one scene per seed, rebuilt every reset).

    **Success Conditions:**
    - none; an episode lasts the view budget (`max_episode_steps`, 40 by default).

    `get_state_dict()` holds the belief and the episode's history beside the simulator's
    state, so `set_state_dict` restores the observation exactly.
    """

    SUPPORTED_REWARD_MODES = ("dense", "normalized_dense", "none")
    SUPPORTED_OBS_MODES = ("state_dict", "state")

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
    def observation_dict_space(self) -> gym.spaces.Dict:
        """The (unbatched) Dict space of the paper's observation."""
        return observation_space(self.grid.shape[:2], self.nbv.obs.history)

    @property
    def single_observation_space(self) -> gym.spaces.Space:
        """The Dict space, or in obs mode `state` its flattened Box (float32)."""
        space = self.observation_dict_space
        return gym.spaces.flatten_space(space) if self.obs_mode == "state" else space

    # ------------------------------------------------------------------ episodes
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
            self._feasible = torch.ones(n, dtype=torch.bool, device=self.device)
            self._repeat = torch.zeros(n, device=self.device)
        else:
            prior = Belief.prior(self.grid, NUM_CLASSES, len(env_idx), self.device)
            self.belief.alpha[env_idx], self.belief.beta[env_idx] = prior.alpha, prior.beta
            self.belief.lam[env_idx] = prior.lam
            self.history.clear(env_idx)
            self._feasible[env_idx], self._repeat[env_idx] = True, 0.0
        self._clear_caches()

    def _clear_caches(self) -> None:
        """The caches of the episode's scene and belief (collision worlds, ground truths,
        mIoUs): objects never move in this task, so they live until the scene or belief is
        replaced (settling, reset, `set_state_dict`)."""
        self._worlds: dict[int, CollisionWorld] = {}
        self._truths: dict[int, GroundTruth] = {}
        self._quality: torch.Tensor | None = None

    def _settle(self, env_idx: torch.Tensor, steps: int) -> None:
        """Physics settling moves the objects: the episode's caches start after it."""
        super()._settle(env_idx, steps)
        self._clear_caches()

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
        """Take each env's view: plan it, put the arm at its goal, fuse the new frame into
        the belief. Observation, info and reward then come from the hooks in ManiSkill's
        `step` (`_get_obs_extra`, `evaluate`, `compute_dense_reward`).

        The one override of ManiSkill's step machinery, kept to what no hook can do: its
        `_step_action` hands the action to the agent's controller (joint position targets
        here, which a view is not) and runs physics. A view's move is kinematic instead (the
        path is collision-checked). Physics would add nothing to it and cost exactness:
        measured, running ManiSkill's control step after the move costs 2.4 ms and, after a
        `set_state_dict` (which wakes the objects), moves them (2e-5 in their poses), so the same
        view gave another observation (291 of 12,800 enriched cells); without it a restored
        state repeats its next step exactly."""
        a = torch.as_tensor(action, dtype=torch.float32, device=self.device).reshape(-1, 6)
        if a.shape[0] != self.num_envs:
            raise ValueError(f"action: need [{self.num_envs}, 6] (one view per env)")
        position, target = self.nbv.view_space.to_world(a.cpu(), self.task_config.shelf)
        feasible = self._move_camera_kinematic(position, target)
        self._gain_before = self._gain_state()
        evidence = self._integrate_view(feasible)
        self.history.push(evidence_heights(evidence, feasible), a)
        self._record_views(position.to(self.device), target.to(self.device), feasible)
        return a

    def _move_camera_kinematic(self, position: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Plan each env's camera move (the mapping loop's IK + collision-checked path) and put
        the feasible ones at their goal at once: the path touches nothing, so the arm's motion
        along it changes no object, and training needs no control steps for it. [B] feasible."""
        check = self.nbv.camera_check
        moves = [
            self.plan_camera_move(position[i], target[i], i, check) for i in range(self.num_envs)
        ]
        robot = self.agent.robot
        q = robot.get_qpos().clone()
        for i, m in enumerate(moves):
            if m.feasible:
                q[i] = m.path[-1].to(self.device)
        self.agent.reset(q)
        robot.set_joint_drive_targets(q, joints=robot.get_active_joints())
        if self.gpu_sim_enabled:  # as ManiSkill's set_state_dict after a state change
            self.scene._gpu_apply_all()
            self.scene.px.gpu_update_articulation_kinematics()
            self.scene._gpu_fetch_all()
        return torch.tensor([m.feasible for m in moves], device=self.device)

    def _integrate_view(self, feasible: torch.Tensor) -> Evidence:
        """Render the wrist camera, fuse the frame and update the belief by the observation
        CNABU; an infeasible view observes nothing and keeps its env's belief."""
        evidence = self.observe(self.grid, self._fusion, self.device)
        keep = feasible[:, None, None, None]
        evidence = Evidence(
            evidence.occupied & keep,
            evidence.free & keep,
            torch.where(feasible[:, None, None], evidence.semantic, -1),
        )
        new = self._updater.update(self.belief, evidence)
        self.belief = Belief(
            torch.where(keep, new.alpha, self.belief.alpha),
            torch.where(keep, new.beta, self.belief.beta),
            torch.where(keep, new.lam, self.belief.lam),
        )
        self._quality = None
        return evidence

    def _record_views(
        self, position: torch.Tensor, target: torch.Tensor, feasible: torch.Tensor
    ) -> None:
        """r_repeat of each env's view against its episode's executed views; records it."""
        direction = target - position
        direction = direction / direction.norm(dim=-1, keepdim=True)
        repeat = repeat_penalty(position, direction, self.history, self.nbv.reward)
        self._repeat = torch.where(feasible, repeat, 0.0)
        self._feasible = feasible
        self.history.add_views(position, direction, feasible)

    def map_quality(self) -> torch.Tensor:
        """[B, 2] occupancy and semantic mIoU of the current belief (cached per step)."""
        if self._quality is None:
            self._quality = map_quality(self.belief, self.ground_truths()).to(self.device)
        return self._quality

    def _gain_state(self) -> torch.Tensor:
        """What the reward variant's gain is measured on: [B, 2] mIoUs or [B] uncertainty."""
        if self.nbv.reward.reward == "privileged":
            return self.map_quality()
        return mean_uncertainty(self.belief)

    # ------------------------------------------------------------------ obs / info / reward
    def _get_obs_extra(self, info: dict) -> dict[str, torch.Tensor]:
        """The paper's observation of each env's belief and history (batched tensors)."""
        return observation(self.belief, self.history, self.nbv.obs)

    def _get_obs_state_dict(self, info: dict) -> dict[str, torch.Tensor]:
        """The task's observation is the whole state observation, without ManiSkill's
        {agent, extra} nesting (the arm's joints are not part of the paper's observation, and
        SB3's MultiInputPolicy takes no nested Dict). Obs mode `state`: one row per env and
        entry in the Dict space's key order, which ManiSkill's flattening joins into the
        vector `gym.spaces.flatten` gives."""
        obs = self._get_obs_extra(info)
        if self.obs_mode == "state":
            return {k: obs[k].flatten(1) for k in self.observation_dict_space}
        return obs

    def evaluate(self) -> dict:
        """MEM-Shelf-v1's events, plus per env: the last view's feasibility and r_repeat, the
        belief's mIoUs and mean uncertainty."""
        info = super().evaluate()
        quality = self.map_quality()
        info.update(
            feasible=self._feasible,
            repeat=self._repeat,
            occ_miou=quality[:, 0],
            sem_miou=quality[:, 1],
            uncertainty=mean_uncertainty(self.belief),
        )
        return info

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        """The NBV reward of the view just taken (`view_rewards`): its gain from the state
        before the view to `info`'s, its repeat penalty, its feasibility."""
        if self.nbv.reward.reward == "privileged":
            after = torch.stack([info["occ_miou"], info["sem_miou"]], dim=-1)
        else:
            after = info["uncertainty"]
        return view_rewards(
            self._gain_before, after, info["repeat"], info["feasible"], self.nbv.reward
        )

    def compute_normalized_dense_reward(
        self, obs: Any, action: torch.Tensor, info: dict
    ) -> torch.Tensor:
        """The dense reward divided by its largest value (`NBVRewardConfig.max_reward`)."""
        return self.compute_dense_reward(obs, action, info) / self.nbv.reward.max_reward

    # ------------------------------------------------------------------ state
    def get_state_dict(self) -> dict:
        """ManiSkill's simulator state plus the task's (`nbv`): belief, history (height maps,
        actions, views), step count, the last view's feasibility and r_repeat, each [B, ...]
        flattened to [B, n] as ManiSkill's flat `get_state` needs."""
        state = super().get_state_dict()
        h = self.history
        task = {
            "alpha": self.belief.alpha,
            "beta": self.belief.beta,
            "lam": self.belief.lam,
            "heights": h.heights,
            "actions": h.actions,
            "views": h.views,
            "executed": h.executed,
            "elapsed_steps": self._elapsed_steps,
            "feasible": self._feasible,
            "repeat": self._repeat,
        }
        state["nbv"] = {k: (v.flatten(1) if v.ndim > 1 else v).clone() for k, v in task.items()}
        return state

    def set_state_dict(self, state: dict, env_idx: torch.Tensor | None = None) -> None:
        """Restore the simulator's and, when `state` holds it (`nbv`), the task's state (rows
        of `env_idx`, or all envs); `check_state_dict` accepts it first."""
        super().set_state_dict(state, env_idx)
        if "nbv" in state:
            self._set_task_state(state["nbv"], env_idx)
        self._clear_caches()

    def check_state_dict(self, state: dict, rows: int) -> None:
        """MEM-Shelf-v1's check of the simulator's groups, then of the task's `nbv` group
        when present: `get_state_dict()`'s keys, [rows, n] (or [rows]) with its n (the
        number of past views T is free: `views` [rows, 6 T], `executed` [rows, T]), finite
        values. ValueError naming the key otherwise."""
        sim = {k: v for k, v in state.items() if k != "nbv"} if isinstance(state, dict) else state
        super().check_state_dict(sim, rows)
        if "nbv" not in state:
            return
        task, reference = state["nbv"], self.get_state_dict()["nbv"]
        if not isinstance(task, dict) or set(task) != set(reference):
            raise ValueError(f"state['nbv']: need a dict with the keys {sorted(reference)}")
        executed = torch.as_tensor(task["executed"])
        views = executed.shape[-1] if executed.ndim == 2 else -1
        for key, ref in reference.items():
            t = torch.as_tensor(task[key])
            width = {"views": 6 * views, "executed": views}.get(key, ref.shape[-1])
            expected = (rows,) if ref.ndim == 1 else (rows, width)
            if tuple(t.shape) != expected:
                raise ValueError(
                    f"state['nbv'][{key!r}]: expected shape {expected}, got {tuple(t.shape)}"
                )
            if t.is_floating_point() and not bool(torch.isfinite(t).all()):
                raise ValueError(f"state['nbv'][{key!r}]: contains NaN or inf")

    def _set_task_state(self, task: dict, env_idx: torch.Tensor | None) -> None:
        rows = torch.arange(self.num_envs) if env_idx is None else torch.as_tensor(env_idx)
        rows = rows.to(self.device)
        b, h = self.belief, self.history
        for tensor, key in ((b.alpha, "alpha"), (b.beta, "beta"), (b.lam, "lam")):
            tensor[rows] = task[key].to(tensor).view(len(rows), *tensor.shape[1:])
        h.heights[rows] = task["heights"].to(h.heights).view(len(rows), *h.heights.shape[1:])
        h.actions[rows] = task["actions"].to(h.actions).view(len(rows), *h.actions.shape[1:])
        views = task["views"].to(h.views).view(len(rows), -1, 6)
        executed = task["executed"].to(h.executed).view(len(rows), -1)
        h.set_views(rows, views, executed)
        self._elapsed_steps[rows] = task["elapsed_steps"].to(self._elapsed_steps)
        self._feasible[rows] = task["feasible"].to(self._feasible)
        self._repeat[rows] = task["repeat"].to(self._repeat)


register(ENV_ID, MEMShelfNBVEnv, max_episode_steps=DEFAULT_BUDGET)
"""ManiSkill's registry; the gymnasium ID is registered lazily by `import mem_maniskill`."""
