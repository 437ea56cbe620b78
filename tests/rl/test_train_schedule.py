"""Evaluations and checkpoints of `mem train-nbv` fall on their intervals, also after a resume."""

import gymnasium as gym
from stable_baselines3 import SAC

from mem_maniskill.rl.train import TrainNBVConfig, _Progress


def _started_at(step: int, tmp_path) -> _Progress:
    """The training callback as `learn` starts it for a model that is at `step`."""
    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), buffer_size=10, learning_starts=0)
    model.num_timesteps = step
    cfg = TrainNBVConfig(out=tmp_path, eval_every=2000, checkpoint_every=500)
    cb = _Progress(cfg, 6000, eval_env=None, eval_seeds=[], fingerprint="test")
    cb.init_callback(model)
    cb.on_training_start({}, {})
    cb.bar.close()
    return cb


def test_a_resumed_run_keeps_the_interval_grid(tmp_path):
    resumed = _started_at(1500, tmp_path)  # resumed from the step-1500 checkpoint
    assert resumed.last_eval == 0  # the next evaluation is at 2000, not 3500
    assert resumed.last_ckpt == 1500  # the checkpoint it resumed from
    assert (_started_at(4100, tmp_path).last_eval, _started_at(0, tmp_path).last_eval) == (4000, 0)
