"""MEM-ShelfNBV-v1 on the real simulator: API conformance, infeasible views, a few SAC steps,
saving and reloading the policy, and the errors of bad input."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

from mem_maniskill.rl.nbv_env import ENV_ID, NBVConfig
from mem_maniskill.rl.observation import observation_space
from mem_maniskill.rl.policy import (
    NBVExtractor,
    NBVPolicy,
    check_observation_space,
    load_sac,
    save_policy,
)
from mem_maniskill.rl.train import TrainNBVConfig, make_nbv_env

INFEASIBLE = np.array([1, 1, 1, -1, -1, -1], dtype=np.float32)
"""Camera high and right looking down-left: the arm would hit the top board."""
VIEWS = [
    np.array(a, dtype=np.float32)
    for a in (
        [0, -1, -0.5, 0, 0, -0.5],
        [-0.8, -1, -0.5, 0.5, 0, -0.5],
        [0.8, -1, -0.5, -0.5, 0, -0.5],
    )
]


@pytest.fixture(scope="module")
def nbv_env():
    env = make_nbv_env(budget=3, reward="uncertainty")
    yield env
    env.close()


def test_registered_with_the_view_budget():
    import mem_maniskill  # noqa: F401

    assert gym.spec(ENV_ID).max_episode_steps == 40


def test_gymnasium_and_sb3_env_checks(nbv_env):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    # ManiSkill's wrappers cannot be re-made from a spec: the close check (which does) is skipped.
    gym_check(nbv_env, skip_render_check=True, skip_close_check=True)
    sb3_check(nbv_env, warn=True)


def test_episode_lasts_the_budget_and_views_lower_uncertainty(nbv_env):
    obs, info = nbv_env.reset(seed=3)
    assert nbv_env.observation_space.contains(obs)
    assert float(np.abs(obs["heights"]).max()) == 0  # no view yet
    rewards, truncs = [], []
    for a in (
        [0, -1, -0.5, 0, 0, -0.5],
        [-0.8, -1, -0.5, 0.5, 0, -0.5],
        [0.8, -1, -0.5, -0.5, 0, -0.5],
    ):
        obs, r, term, trunc, info = nbv_env.step(np.array(a, dtype=np.float32))
        assert info["feasible"] and not term
        rewards.append(r)
        truncs.append(trunc)
    assert truncs == [False, False, True]
    assert rewards[0] > 1.0  # the first view removes much uncertainty
    assert obs["heights"][-1].max() > 0 and obs["enriched"][2].min() < 255
    assert np.allclose(obs["actions"][-1], [0.8, -1, -0.5, -0.5, 0, -0.5])


def test_reward_modes_dense_and_normalized():
    """ManiSkill's reward modes: `dense` (the default) and `normalized_dense` (dense / 2 w1)."""
    from mem_maniskill.rl.nbv_env import MEMShelfNBVEnv

    assert MEMShelfNBVEnv.SUPPORTED_REWARD_MODES == ("dense", "normalized_dense", "none")
    assert MEMShelfNBVEnv.SUPPORTED_OBS_MODES[0] == "state_dict"


def test_state_dict_round_trip_restores_observation_and_next_step(nbv_env):
    """Step, save, step more, restore: the observation is the saved one, and the next view
    gives the same observation and reward as it did after the save (belief, history, views
    and step count all restored)."""
    u = nbv_env.unwrapped
    nbv_env.reset(seed=3)
    for a in VIEWS[:2]:
        saved, *_ = nbv_env.step(a)
    state = u.get_state_dict()
    after, r_after, _, trunc_after, _ = nbv_env.step(VIEWS[0])  # a repeat of the first view
    moved, *_ = nbv_env.step(VIEWS[2])
    assert not np.array_equal(moved["heights"], saved["heights"])
    u.set_state_dict(state)
    restored = {k: v[0].cpu().numpy() for k, v in u.get_obs().items()}
    assert all(np.array_equal(restored[k], saved[k]) for k in saved)
    again, r_again, _, trunc_again, _ = nbv_env.step(VIEWS[0])
    assert all(np.array_equal(again[k], after[k]) for k in after)
    assert r_again == pytest.approx(r_after, abs=1e-6) and trunc_again == trunc_after
    assert r_after < 0  # the repeat penalty of the restored views is part of it
    cut = {**state, "nbv": {**state["nbv"], "alpha": state["nbv"]["alpha"][:, :10]}}
    with pytest.raises(ValueError, match=r"state\['nbv'\]\['alpha'\]: expected shape"):
        u.set_state_dict(cut)


def test_state_obs_mode_is_the_dict_flattened():
    """obs_mode="state": one float vector, `gym.spaces.flatten` of the Dict observation."""
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    from mem_maniskill.rl.observation import observation

    env = CPUGymWrapper(gym.make(ENV_ID, obs_mode="state", max_episode_steps=2))
    try:
        u = env.unwrapped
        space = u.observation_dict_space
        n = gym.spaces.flatdim(space)
        assert n == 4 * 80 * 40 + 4 * 80 * 40 + 4 * 6
        assert env.observation_space.shape == (n,) and env.observation_space.dtype == np.float32
        obs, _ = env.reset(seed=3)
        obs, *_ = env.step(VIEWS[0])
        assert obs.shape == (n,) and obs.dtype == np.float32 and env.observation_space.contains(obs)
        as_dict = {
            k: v[0].cpu().numpy() for k, v in observation(u.belief, u.history, u.nbv.obs).items()
        }
        assert as_dict["heights"].max() > 0  # the view saw something: not a trivial match
        assert np.array_equal(obs, gym.spaces.flatten(space, as_dict))
    finally:
        env.close()


def test_step_stages_cover_the_step(nbv_env):
    """`mem bench nbv-env`'s stage table on the real step: every stage is timed, the shares
    add up to the step, and the env's own methods are back afterwards."""
    from mem_maniskill.eval.bench import NBV_STAGES, nbv_step_stages, stage_table

    stages = nbv_step_stages(nbv_env, VIEWS[:2], seed=3)
    assert set(stages["stage_ms"]) == {*NBV_STAGES, "other"}
    assert all(stages["stage_ms"][k] > 0 for k in NBV_STAGES)
    assert sum(stages["stage_share"].values()) == pytest.approx(1.0, abs=0.01)
    assert stages["reference_step_ms_uninstrumented"] > 0
    assert stages["reference_open3d_fusion_ms"] > 0
    u = nbv_env.unwrapped
    assert not {"get_obs", "get_info", "observe", "camera_frame"} & set(vars(u))
    table = stage_table(stages)
    assert all(name in table for name in NBV_STAGES) and "Open3D" in table


def test_seeded_resets_repeat_and_differ(nbv_env):
    """The same seed and view give the same observation and reward; another seed another scene."""
    view = np.array([0, -1, -0.5, 0, 0, -0.5], dtype=np.float32)

    def first_view(seed: int):
        nbv_env.reset(seed=seed)
        obs, r, *_ = nbv_env.step(view)
        return obs, r

    (a, ra), (b, _), (c, rc) = first_view(4), first_view(5), first_view(4)
    assert all(np.array_equal(a[k], c[k]) for k in a) and ra == rc
    assert not np.array_equal(a["heights"], b["heights"])


def test_infeasible_view_is_penalised_with_an_empty_observation(nbv_env):
    nbv_env.reset(seed=3)
    u = nbv_env.unwrapped
    p, t = u.nbv.view_space.to_world(torch.as_tensor(INFEASIBLE)[None], u.task_config.shelf)
    assert not u.plan_camera_move(p[0], t[0]).feasible
    before = u.belief.clone()
    obs, r, _, _, info = nbv_env.step(INFEASIBLE)
    assert not info["feasible"]
    assert r == pytest.approx(-u.nbv.reward.feasibility_penalty)
    assert obs["heights"].max() == 0
    assert torch.equal(u.belief.alpha, before.alpha)
    with pytest.raises(ValueError, match="action"):
        nbv_env.step(np.full(6, np.nan, dtype=np.float32))


THROUGH_THE_TOP_BOARD = np.array([-0.19, 0.82, -0.91, 0.65, -0.17, 0.66], dtype=np.float32)
"""From scene 3's reset arm: a free goal whose straight joint path sweeps the top board."""


def test_the_training_mode_checks_only_the_goal_and_the_bench_counts_where_it_differs(nbv_env):
    """camera_check="goal" accepts every view the exact check does and, here, one whose
    path hits the shelf; the env in that mode takes it. `mem bench nbv-env` counts both."""
    from mem_maniskill.eval.bench import camera_check_disagreement

    nbv_env.reset(seed=3)
    u = nbv_env.unwrapped
    p, t = u.nbv.view_space.to_world(
        torch.as_tensor(THROUGH_THE_TOP_BOARD)[None], u.task_config.shelf
    )
    exact, goal = (u.plan_camera_move(p[0], t[0], 0, check) for check in ("path", "goal"))
    assert (exact.feasible, exact.reason, goal.feasible) == (False, "collision:top_board", True)
    assert not torch.allclose(goal.path[-1], exact.path[0])  # the goal, not the start
    counts = camera_check_disagreement(nbv_env, [THROUGH_THE_TOP_BOARD, *VIEWS[:1]], seed=3)
    assert counts == {
        "both_feasible": 1,
        "both_infeasible": 0,
        "goal_only": 1,
        "path_only": 0,
        "views": 2,
        "disagreement": 0.5,
    }
    env = make_nbv_env(budget=3, reward="uncertainty", camera_check="goal")
    try:
        env.reset(seed=3)
        _, _, _, _, info = env.step(THROUGH_THE_TOP_BOARD)
        assert info["feasible"]
        q = env.unwrapped.agent.robot.get_qpos()[0]
        assert torch.allclose(q, goal.path[-1].to(q), atol=1e-4)
    finally:
        env.close()
    with pytest.raises(ValueError, match="camera_check='exact': allowed path, goal"):
        NBVConfig(camera_check="exact").validate()  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="camera_check='exact': allowed path, goal"):
        TrainNBVConfig(camera_check="exact").validate()


def test_unknown_reward_variant_is_refused():
    import mem_maniskill  # noqa: F401

    with pytest.raises(ValueError, match="reward='coverage'"):
        gym.make(ENV_ID, reward="coverage")


def test_sac_steps_save_reload_and_act_deterministically(nbv_env, tmp_path):
    model = SAC(
        "MultiInputPolicy",
        nbv_env,
        buffer_size=50,
        batch_size=4,
        learning_starts=2,
        policy_kwargs=dict(features_extractor_class=NBVExtractor, net_arch=[32, 32]),
        seed=0,
    )
    model.learn(4)
    assert model.num_timesteps == 4 and model.replay_buffer.size() == 4
    path = tmp_path / "policy.zip"
    save_policy(model, path)
    obs, _ = nbv_env.reset(seed=5)
    space = observation_space((80, 40), 4)
    loaded = NBVPolicy(load_sac(path, expected=space))
    batch = {k: torch.as_tensor(v)[None] for k, v in obs.items()}
    a1, a2 = loaded.act(batch), loaded.act(batch)
    assert torch.equal(a1, a2) and a1.shape == (1, 6) and float(a1.abs().max()) <= 1
    ref, _ = model.predict(obs, deterministic=True)
    assert np.allclose(a1[0].numpy(), ref, atol=1e-5)

    with pytest.raises(ValueError, match="trained on another grid or history"):
        check_observation_space(
            loaded.model.observation_space, observation_space((80, 40), 3), path
        )
    broken = tmp_path / "broken.zip"
    broken.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(ValueError, match="not a readable SAC checkpoint"):
        load_sac(broken)
    with pytest.raises(FileNotFoundError, match="mem train-nbv"):
        load_sac(tmp_path / "missing.zip")


def test_train_config_refuses_zero_envs():
    with pytest.raises(ValueError, match="num_envs=0"):
        TrainNBVConfig(num_envs=0).validate()


@pytest.mark.parametrize("privileged", [False, True])
def test_shipped_policy_loads_and_acts_deterministically(privileged):
    from mem_maniskill.planning.loop import EpisodeConfig

    path = EpisodeConfig().policy_path(privileged)
    policy = NBVPolicy(load_sac(path, expected=observation_space((80, 40), 4)))
    obs = observation_space((80, 40), 4).sample()
    batch = {k: torch.as_tensor(v)[None] for k, v in obs.items()}
    a1, a2 = policy.act(batch), policy.act(batch)
    assert torch.equal(a1, a2) and a1.shape == (1, 6) and float(a1.abs().max()) <= 1


def test_draws_sample_the_actor_distribution_with_one_forward_pass():
    """`draws` (one network pass, n samples, an optional seeded stream) samples SB3's own
    squashed Gaussian: the same moments as the actor's stochastic forward pass."""
    from mem_maniskill.planning.loop import EpisodeConfig

    policy = NBVPolicy(load_sac(EpisodeConfig().policy_path(False)))
    space = observation_space((80, 40), 4)
    space.seed(0)
    batch = {k: torch.as_tensor(v)[None] for k, v in space.sample().items()}
    torch.manual_seed(0)
    drawn = policy.draws(batch, 2000)
    actor = policy.model.policy.actor
    with torch.no_grad():
        one_by_one = torch.cat([actor(batch, deterministic=False) for _ in range(300)])
    assert drawn.shape == (2000, 6) and float(drawn.abs().max()) <= 1
    # Same distribution: means and spreads within 4 standard errors of each other.
    s1, s2 = drawn.std(0), one_by_one.std(0)
    mean_se = (s1**2 / 2000 + s2**2 / 300).sqrt()
    assert bool(((drawn.mean(0) - one_by_one.mean(0)).abs() < 4 * mean_se).all())
    std_se = (s1**2 / 4000 + s2**2 / 600).sqrt()
    assert bool(((s1 - s2).abs() < 4 * std_se).all())
    # Not the deterministic action: every draw differs from it, and the draws spread. (A
    # dimension whose mean lies far past the tanh's bound has almost no spread left in
    # [-1, 1], so the spread is asked of the distribution, not of every dimension.)
    assert bool((drawn != policy.act(batch)).any(dim=1).all())
    assert float(s1.max()) > 0.01
    same = [policy.draws(batch, 8, torch.Generator().manual_seed(7)) for _ in range(2)]
    assert torch.equal(*same) and not torch.equal(same[0], policy.draws(batch, 8))
    one = [policy.sample(batch, torch.Generator().manual_seed(7)) for _ in range(2)]
    assert torch.equal(*one) and one[0].shape == (1, 6)
