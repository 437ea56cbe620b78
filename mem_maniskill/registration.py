"""Lazy gymnasium registration of the package's env IDs.

ManiSkill's `register_env` decorator registers at class definition, which needs SAPIEN and
ManiSkill imported. Here each ID is registered with an entry-point string instead, with the
wrappers ManiSkill's registration adds (its batched TimeLimit, no passive env checker since
obs mode "none" has an empty observation space); the env module registers the class with
ManiSkill's own registry when gymnasium first imports it.
"""

from __future__ import annotations

from functools import partial

import gymnasium as gym
from gymnasium.envs.registration import WrapperSpec

ENV_IDS: dict[str, str] = {
    "MEM-Shelf-v1": "mem_maniskill.envs.shelf_env:MEMShelfEnv",
    "MEM-ShelfNBV-v1": "mem_maniskill.rl.nbv_env:MEMShelfNBVEnv",
}
"""Env ID -> entry point (module:class) of every env of the package."""
MAX_EPISODE_STEPS = {"MEM-Shelf-v1": 200, "MEM-ShelfNBV-v1": 40}
"""Env ID -> TimeLimit in control steps."""


def _make_vec(env_id: str, **kwargs):
    """`gym.make_vec` for a ManiSkill env: one batched env in ManiSkill's vector wrapper."""
    from mani_skill.utils.registration import make_vec

    return make_vec(env_id, **kwargs)


def register_envs() -> None:
    """Register every ID of `ENV_IDS` with gymnasium (idempotent)."""
    for env_id, entry_point in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        steps = MAX_EPISODE_STEPS[env_id]
        gym.register(
            env_id,
            entry_point=entry_point,
            vector_entry_point=partial(_make_vec, env_id),
            max_episode_steps=steps,
            disable_env_checker=True,
            additional_wrappers=(
                WrapperSpec(
                    "MSTimeLimit",
                    entry_point="mani_skill.utils.registration:TimeLimitWrapper",
                    kwargs={"max_episode_steps": steps},
                ),
            ),
        )
