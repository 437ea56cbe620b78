"""`mem train-nbv --warm-start`: a fresh run starts from another run's replay buffer, and
a run of other settings or another observation layout is refused."""

import json

import numpy as np
import pytest

from mem_maniskill.rl.policy import untrained_sac
from mem_maniskill.rl.train import Hyperparams, TrainNBVConfig, check_warm_start, warm_start


def _hp(budget: int = 20, reward: str = "uncertainty") -> Hyperparams:
    return Hyperparams(10, "MultiInputPolicy", {}, {}, budget, reward)


def _earlier_run(tmp_path, transitions: int, buffer_size: int = 50):
    """A train-nbv OUT with config.json and a checkpointed replay buffer."""
    model = untrained_sac(buffer_size, seed=0)
    space = model.observation_space
    rng = np.random.default_rng(0)
    for i in range(transitions):
        obs = {k: space[k].sample()[None] for k in space}
        action = rng.uniform(-1, 1, (1, 6)).astype(np.float32)
        model.replay_buffer.add(obs, obs, action, np.array([float(i)]), np.zeros(1), [{}])
    (tmp_path / "checkpoint").mkdir()
    model.save_replay_buffer(tmp_path / "checkpoint" / "replay_buffer.pkl")
    config = {"hyperparams": {"budget": 20, "reward": "uncertainty"}}
    (tmp_path / "config.json").write_text(json.dumps(config))
    return model


def test_a_fresh_model_gets_the_earlier_transitions(tmp_path):
    earlier = _earlier_run(tmp_path, 7)
    check_warm_start(tmp_path, _hp())
    fresh = untrained_sac(50, seed=1)
    assert warm_start(fresh, tmp_path) == 7
    got, want = fresh.replay_buffer, earlier.replay_buffer
    assert np.array_equal(got.rewards[:7, 0], np.arange(7.0))
    assert np.array_equal(got.actions[:7], want.actions[:7])
    for key in want.observations:
        assert np.array_equal(got.observations[key][:7], want.observations[key][:7])


def test_another_budget_reward_or_buffer_is_refused(tmp_path):
    _earlier_run(tmp_path, 3)
    with pytest.raises(ValueError, match="budget is 20, this run's 40"):
        check_warm_start(tmp_path, _hp(budget=40))
    with pytest.raises(ValueError, match="reward is 'uncertainty', this run's 'privileged'"):
        check_warm_start(tmp_path, _hp(reward="privileged"))
    with pytest.raises(ValueError, match="replay buffer of .* x 50, this run has .* x 80"):
        warm_start(untrained_sac(80, seed=1), tmp_path)
    with pytest.raises(FileNotFoundError, match="warm_start=.*: no config.json"):
        TrainNBVConfig(warm_start=tmp_path / "elsewhere").validate()
