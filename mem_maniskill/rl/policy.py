"""The SAC agent's feature extractor (paper Sec. IV-A) and loading a trained policy.

Extractor: three conv layers (16, 32, 64 filters, LeakyReLU, global average pooling) for the
enriched map, the same for the height-map history, an MLP of 64 for the action history; the
three are concatenated and projected to 128 features. The actor and the critics each have
their own extractor (`share_features_extractor: false`): SB3 trains a shared extractor by the
actor's loss only, so the critics would have to fit values on features they cannot shape.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from mem_maniskill.rl.observation import observation_space


def _conv_encoder(channels: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for c_in, c_out in ((channels, 16), (16, 32), (32, 64)):
        layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.LeakyReLU()]
    return nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten())


class NBVExtractor(BaseFeaturesExtractor):
    """Enriched map + height history + action history -> `features_dim` features."""

    def __init__(self, observation_space: gym.spaces.Dict, features_dim: int = 128):
        super().__init__(observation_space, features_dim)
        self.enriched = _conv_encoder(observation_space["enriched"].shape[0])
        self.heights = _conv_encoder(observation_space["heights"].shape[0])
        n_act = int(np.prod(observation_space["actions"].shape))
        self.actions = nn.Sequential(nn.Flatten(), nn.Linear(n_act, 64), nn.LeakyReLU())
        self.project = nn.Sequential(nn.Linear(64 * 3, features_dim), nn.LeakyReLU())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        # SB3 has already scaled the uint8 maps to [0, 1].
        parts = [self.enriched(obs["enriched"]), self.heights(obs["heights"])]
        return self.project(torch.cat(parts + [self.actions(obs["actions"])], dim=1))


def untrained_sac(buffer_size: int, seed: int | None = None, **kwargs) -> SAC:
    """A SAC agent with the NBV extractor on the NBV observation/action spaces of the coarse
    grid, without an env (for GPU timing and for tests that need a policy file)."""

    class Spaces(gym.Env):
        observation_space = observation_space((80, 40), 4)
        action_space = gym.spaces.Box(-1.0, 1.0, (6,), dtype="float32")

    return SAC(
        "MultiInputPolicy",
        Spaces(),
        buffer_size=buffer_size,
        policy_kwargs=dict(features_extractor_class=NBVExtractor, share_features_extractor=False),
        seed=seed,
        **kwargs,
    )


def check_observation_space(model_space: gym.Space, expected: gym.Space, path: Path) -> None:
    """Raise ValueError when a policy was trained on another observation layout."""
    if not isinstance(model_space, gym.spaces.Dict) or set(model_space) != set(expected):
        raise ValueError(f"{path}: policy observation keys {model_space} != {list(expected)}")
    for key, space in expected.items():
        got = model_space[key]
        if got.shape != space.shape or got.dtype != space.dtype:
            raise ValueError(
                f"{path}: policy observation '{key}' is {got.shape} {got.dtype}, this env "
                f"gives {space.shape} {space.dtype} (trained on another grid or history?)"
            )


def load_sac(
    path: str | os.PathLike, env=None, device: str = "cpu", expected: gym.Space | None = None
) -> SAC:
    """A saved SAC model; a missing, corrupt or mismatched file raises a clear error."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"NBV policy {path} not found; train one with `mem train-nbv` or pass its path"
        )
    try:
        model = SAC.load(path, env=env, device=device)
    except (zipfile.BadZipFile, EOFError, KeyError, RuntimeError, ValueError) as e:
        if isinstance(e, ValueError) and "observation" in str(e).lower():
            raise ValueError(f"{path}: {e}") from e
        raise ValueError(f"{path}: not a readable SAC checkpoint ({type(e).__name__}: {e})") from e
    if expected is not None:
        check_observation_space(model.observation_space, expected, path)
    return model


class NBVPolicy:
    """A trained view policy: observation dict (batched torch, as the env gives) -> action."""

    def __init__(self, model: SAC):
        self.model = model
        self.model.policy.set_training_mode(False)

    def _batch(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {k: v.to(self.model.policy.device) for k, v in obs.items()}

    @torch.no_grad()
    def act(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Deterministic actions [B, 6] in [-1, 1] (the squashed mean of the actor)."""
        return self.model.policy.actor(self._batch(obs), deterministic=True).clamp(-1, 1).cpu()

    @torch.no_grad()
    def sample(
        self, obs: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Actions [B, 6] sampled from the actor's squashed Gaussian (from `generator`'s
        stream when given, else torch's global one)."""
        mean, log_std, _ = self.model.policy.actor.get_action_dist_params(self._batch(obs))
        return _squashed(mean, log_std, generator)

    @torch.no_grad()
    def draws(
        self, obs: dict[str, torch.Tensor], n: int, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """n actions [n, 6] sampled from the actor's squashed Gaussian on one observation
        (batch of one): the networks run once, the distribution is sampled n times."""
        first = self._batch({k: v[:1] for k, v in obs.items()})
        mean, log_std, _ = self.model.policy.actor.get_action_dist_params(first)
        return _squashed(mean.expand(n, -1), log_std.expand(n, -1), generator)


def _squashed(
    mean: torch.Tensor, log_std: torch.Tensor, generator: torch.Generator | None
) -> torch.Tensor:
    """tanh(mean + std * eps), eps ~ N(0, 1): SB3's squashed diagonal Gaussian, on CPU."""
    mean, std = mean.cpu(), log_std.exp().cpu()
    eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
    return torch.tanh(mean + std * eps).clamp(-1, 1)
