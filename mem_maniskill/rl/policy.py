"""The SAC agent's feature extractor (paper Sec. IV-A) and loading a trained policy.

Extractor: three conv layers (16, 32, 64 filters, LeakyReLU, global average pooling) for the
enriched map, the same for the height-map history, an MLP of 64 for the action history; the
three are concatenated and projected to 128 features. The actor and the critics each have
their own extractor (`share_features_extractor: false`): SB3 trains a shared extractor by the
actor's loss only, so the critics would have to fit values on features they cannot shape.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.save_util import recursive_getattr
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from mem_maniskill.cnabu.checkpoint import load_tensors
from mem_maniskill.fileio import config_from_dict, config_json, save_atomic
from mem_maniskill.rl.observation import observation_space
from mem_maniskill.rl.sac import NBVSAC


def _conv_encoder(channels: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for c_in, c_out in ((channels, 16), (16, 32), (32, 64)):
        layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.LeakyReLU(inplace=True)]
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
        # Conv weights channels-last: the convs then run (and hand on) that layout, which
        # trains faster on CPU than the default one (`mem bench sac` times both).
        self.to(memory_format=torch.channels_last)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        # SB3 has already scaled the uint8 maps to [0, 1].
        parts = [self.enriched(obs["enriched"]), self.heights(obs["heights"])]
        return self.project(torch.cat(parts + [self.actions(obs["actions"])], dim=1))


def sac_on_spaces(
    obs_space: gym.spaces.Dict, act_space: gym.spaces.Box, buffer_size: int, **kwargs
) -> SAC:
    """A SAC agent (`NBVSAC`, "MultiInputPolicy" with the NBV extractor) on these spaces,
    without an env: the agent a policy file is loaded into, and the one of benches and tests."""

    class Spaces(gym.Env):
        observation_space, action_space = obs_space, act_space

    policy_kwargs = dict(kwargs.pop("policy_kwargs", {}), features_extractor_class=NBVExtractor)
    return NBVSAC(
        "MultiInputPolicy", Spaces(), buffer_size=buffer_size, policy_kwargs=policy_kwargs, **kwargs
    )


def untrained_sac(buffer_size: int, seed: int | None = None, **kwargs) -> SAC:
    """A SAC agent with the NBV extractor on the NBV observation/action spaces of the coarse
    grid, without an env (for GPU timing and for tests that need a policy file)."""
    return sac_on_spaces(
        observation_space((80, 40), 4),
        gym.spaces.Box(-1.0, 1.0, (6,), dtype="float32"),
        buffer_size,
        policy_kwargs=dict(share_features_extractor=False),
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


POLICY_FORMAT = 1
"""Layout of the policy files `save_policy` writes: a zip of `header.json` (`PolicyHeader`)
and one `torch.save` file of tensors per state dict, named as Stable-Baselines3 names them
(`policy.pth`, `actor.optimizer.pth`, ..., `pytorch_variables.pth`). Stable-Baselines3's own
zips keep the agent's settings cloudpickled in `data`; this package never reads those."""
VARIABLES = "pytorch_variables"


@dataclass
class BoxSpec:
    """A Box space as JSON values (its bounds are one number each)."""

    name: str
    shape: tuple[int, ...]
    dtype: str
    low: float
    high: float

    @classmethod
    def of(cls, name: str, space: gym.Space) -> BoxSpec:
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"space '{name}' is a {type(space).__name__}, policy files hold Boxes")
        low, high = np.unique(space.low), np.unique(space.high)
        if len(low) != 1 or len(high) != 1:
            raise ValueError(f"space '{name}': bounds differ across elements, not stored")
        return cls(name, tuple(space.shape), str(space.dtype), float(low[0]), float(high[0]))

    def space(self) -> gym.spaces.Box:
        dtype = np.dtype(self.dtype)
        bounds = (np.full(self.shape, v, dtype=dtype) for v in (self.low, self.high))
        return gym.spaces.Box(*bounds, dtype=dtype)


@dataclass
class PolicyHeader:
    """What rebuilds a saved SAC agent (besides the tensors): its spaces, the keyword arguments
    of its networks (the NBV extractor is implied), its entropy coefficient setting ("auto...":
    tuned, else fixed) and its training counters."""

    observation: tuple[BoxSpec, ...]
    action: BoxSpec
    policy_kwargs: dict
    ent_coef: str
    num_timesteps: int
    n_updates: int
    episode_num: int
    format: int = POLICY_FORMAT

    @classmethod
    def of(cls, model: SAC) -> PolicyHeader:
        kwargs = dict(model.policy_kwargs)
        if kwargs.pop("features_extractor_class", None) is not NBVExtractor:
            raise ValueError("policy files hold agents with the NBV extractor only")
        kwargs.pop("use_sde", None)  # set by SB3 itself
        if not isinstance(model.observation_space, gym.spaces.Dict):
            raise ValueError("policy files hold agents of Dict observations only")
        return cls(
            observation=tuple(BoxSpec.of(k, s) for k, s in model.observation_space.items()),
            action=BoxSpec.of("action", model.action_space),
            policy_kwargs=json.loads(json.dumps(kwargs)),
            ent_coef=str(model.ent_coef),
            num_timesteps=int(model.num_timesteps),
            n_updates=int(model._n_updates),
            episode_num=int(model._episode_num),
        )

    def observation_space(self) -> gym.spaces.Dict:
        return gym.spaces.Dict({b.name: b.space() for b in self.observation})

    @property
    def tuned_entropy(self) -> bool:
        return self.ent_coef.startswith("auto")

    def sac_ent_coef(self) -> str | float:
        """The `ent_coef` argument of SAC that builds this agent."""
        return self.ent_coef if self.tuned_entropy else float(self.ent_coef)


def save_policy(model: SAC, path: str | os.PathLike) -> None:
    """Write a SAC agent as a policy file (`POLICY_FORMAT`), atomically."""
    header = config_json(PolicyHeader.of(model))
    params = model.get_parameters()
    variables = {n: recursive_getattr(model, n).detach() for n in model._get_torch_save_params()[1]}

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w") as z:
            z.writestr("header.json", json.dumps(header, indent=1))
            for name, tensors in (*params.items(), (VARIABLES, variables)):
                buf = io.BytesIO()
                torch.save(tensors, buf)
                z.writestr(f"{name}.pth", buf.getvalue())

    save_atomic(path, write)


@dataclass
class PolicyFile:
    """A policy file as read: its header and its state dicts (tensors)."""

    path: Path
    header: PolicyHeader
    params: dict[str, dict]
    """SB3's `get_parameters()` of the saved agent: name -> state dict."""
    variables: dict[str, torch.Tensor]
    """The entropy coefficient: `log_ent_coef` (tuned) or `ent_coef_tensor` (fixed)."""

    def apply(self, model: SAC) -> None:
        """Give `model` the saved networks, optimizer states and entropy coefficient; another
        architecture or entropy setting raises ValueError."""
        names, var_names = model._get_torch_save_params()
        if set(self.params) != set(names) or set(self.variables) != set(var_names):
            raise ValueError(
                f"{self.path}: holds {sorted(self.params)} + {sorted(self.variables)}, the agent "
                f"has {sorted(names)} + {sorted(var_names)} (entropy coefficient fixed in one, "
                "tuned in the other?)"
            )
        try:
            model.set_parameters(self.params, exact_match=True, device=model.device)
        except (RuntimeError, ValueError) as e:
            raise ValueError(f"{self.path}: networks differ from the agent's ({e})") from e
        for name, value in self.variables.items():
            recursive_getattr(model, name).data.copy_(value)


def read_policy(path: str | os.PathLike, device: str = "cpu") -> PolicyFile:
    """Read a policy file: JSON and tensors only (`weights_only=True`); a missing, corrupt,
    pickled or foreign file raises a clear error naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"NBV policy {path} not found; train one with `mem train-nbv` or pass its path"
        )
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if "header.json" not in names:
                raise ValueError(_foreign(path, names))
            header = _header(path, z.read("header.json"))
            tensors = {
                n[: -len(".pth")]: load_tensors(
                    io.BytesIO(z.read(n)), path, "SAC checkpoint", device
                )
                for n in sorted(names)
                if n.endswith(".pth")
            }
    except (zipfile.BadZipFile, EOFError, OSError, KeyError) as e:
        raise ValueError(f"{path}: not a readable SAC checkpoint ({type(e).__name__}: {e})") from e
    variables = tensors.pop(VARIABLES, None)
    if not isinstance(variables, dict) or not all(isinstance(v, dict) for v in tensors.values()):
        raise ValueError(f"{path}: not a readable SAC checkpoint (state dicts missing)")
    return PolicyFile(path, header, tensors, variables)


def _header(path: Path, raw: bytes) -> PolicyHeader:
    """`header.json` checked against `PolicyHeader` (types, format); errors name the file."""
    try:
        data = json.loads(raw)
        found = data.get("format") if isinstance(data, dict) else None
        if found != POLICY_FORMAT:
            raise ValueError(
                f"policy file format {found!r}, this package reads format {POLICY_FORMAT}"
            )
        header = config_from_dict(PolicyHeader, data)
        if not isinstance(header.policy_kwargs, dict):
            raise ValueError(f"policy_kwargs={header.policy_kwargs!r}: expected a mapping")
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: not a readable SAC checkpoint ({e})") from e
    return header


def _foreign(path: Path, names: set[str]) -> str:
    """The error for a zip without a header: a Stable-Baselines3 zip, or something else."""
    if "data" in names:
        return (
            f"{path}: a Stable-Baselines3 zip, whose settings are pickled: this package reads "
            "only policy files of tensors and a JSON header, as `mem train-nbv` writes them. If "
            "you trust the file, convert it once with `mem_maniskill.rl.policy.save_policy("
            "SAC.load(path), new_path)`"
        )
    return f"{path}: not a readable SAC checkpoint (no header.json)"


def load_sac(
    path: str | os.PathLike, device: str = "cpu", expected: gym.Space | None = None
) -> SAC:
    """A saved SAC agent, rebuilt from its header and given its tensors; a missing, corrupt,
    pickled or mismatched file raises a clear error."""
    saved = read_policy(path, device)
    obs_space = saved.header.observation_space()
    if expected is not None:
        check_observation_space(obs_space, expected, saved.path)
    try:
        model = sac_on_spaces(
            obs_space,
            saved.header.action.space(),
            buffer_size=1,
            policy_kwargs=saved.header.policy_kwargs,
            ent_coef=saved.header.sac_ent_coef(),
            device=device,
        )
    except (TypeError, ValueError, AssertionError) as e:
        raise ValueError(f"{saved.path}: its header does not build a SAC agent ({e})") from e
    saved.apply(model)
    model.num_timesteps = saved.header.num_timesteps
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
