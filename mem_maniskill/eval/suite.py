"""Benchmark suites: methods x scenes x trials at one budget and one episode config.

A suite is a YAML file (`tasks/benchmark/paper.yaml`, `quick.yaml`) or the flags of
`mem eval-planning`. Its results folder holds OUT/suite.json (the suite) and one folder per
episode, OUT/<method>/<seed>/<trial>/, whose summary.json records the episode's full config.
The checks here keep a folder to one suite and each episode to the config it was run with.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, replace
from functools import cache
from pathlib import Path

from mem_maniskill.cnabu.inference import default_weights
from mem_maniskill.envs.pushing import PushConfig
from mem_maniskill.fileio import config_from_dict, config_json
from mem_maniskill.planning.loop import EpisodeConfig, get_method

SUITE_KEYS = ("methods", "seeds", "trials", "budget", "hard_scenes", "episode")
"""Keys of a suite YAML (besides comments)."""


@dataclass(frozen=True)
class EpisodeKey:
    """One episode of a suite: a method on a scene in a trial."""

    method: str
    seed: int
    trial: int

    def folder(self, out: Path) -> Path:
        return out / self.method / str(self.seed) / str(self.trial)

    def __str__(self) -> str:
        return f"{self.method}/{self.seed}/{self.trial}"


@dataclass
class Suite:
    """Which episodes a benchmark runs and with which settings."""

    name: str
    """The YAML file's stem ('cli' for a suite given by flags): a results folder holds one."""
    methods: tuple[str, ...]
    seeds: list[int]
    trials: int = 1
    budget: int = 40
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    hard_scenes: bool = False
    """The seeds are benchmark scenes: each must pass the hardness filter."""

    def validate(self) -> None:
        """ValueError naming the field for anything that cannot run, before any episode."""
        for m in self.methods:
            get_method(m)
        if not self.methods or not self.seeds:
            raise ValueError(f"methods={self.methods}, seeds={self.seeds}: both must be non-empty")
        if self.trials < 1 or self.budget < 1:
            raise ValueError(f"trials={self.trials}, budget={self.budget}: both must be >= 1")
        self.episode.validate()
        if self.hard_scenes:
            _check_hard(self.seeds)

    def episodes(self) -> list[EpisodeKey]:
        """All episodes, trial by trial and scene by scene (a partial run has whole scenes)."""
        return [
            EpisodeKey(m, s, t)
            for t in range(self.trials)
            for s in self.seeds
            for m in self.methods
        ]

    def episode_config(self, key: EpisodeKey) -> dict:
        """The full config of an episode as recorded in its summary.json ("config"), with
        digests of the CNABU weights it loads (new default weights are another config)."""
        ep = self.episode
        return {
            "method": key.method,
            "seed": key.seed,
            "trial": key.trial,
            "budget": self.budget,
            "episode": config_json(ep),
            "weights": {
                "obs": _digest(Path(ep.obs_weights or default_weights("obs"))),
                "push": _digest(Path(ep.push_weights or default_weights("push"))),
                **_policy_digest(key.method, ep),
            },
        }

    def to_json(self) -> dict:
        return config_json(self)

    @classmethod
    def from_json(cls, data: dict) -> Suite:
        return cls(
            data["name"],
            tuple(data["methods"]),
            list(data["seeds"]),
            data["trials"],
            data["budget"],
            config_from_dict(EpisodeConfig, data["episode"]),
            data["hard_scenes"],
        )


def _policy_digest(method: str, ep: EpisodeConfig) -> dict[str, str]:
    """{"policy": digest} for the RL methods (their NBV policy is part of the config)."""
    spec = get_method(method)
    if spec.views != "rl":
        return {}
    return {"policy": _digest(ep.policy_path(spec.policy == "privileged"))}


@cache
def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path.is_file() else "missing"


def _check_hard(seeds: list[int]) -> None:
    """ValueError listing the seeds that fail the hardness filter (a hard scene has more than
    3 objects no view of the fixed set sees): benchmark scenes are hard ones only."""
    from mem_maniskill.envs.shelf_env import make_shelf_env
    from mem_maniskill.eval.hardness import scene_hardness

    env = make_shelf_env(obs_mode="none")
    try:
        soft = [h for h in (scene_hardness(env, s, verdict_only=True) for s in seeds) if not h.hard]
    finally:
        env.close()
    if soft:
        listed = ", ".join(f"{h.seed} ({h.hidden_objects} hidden objects)" for h in soft)
        raise ValueError(
            f"seeds: {listed} fail the hardness filter (more than 3 objects no fixed view sees); "
            "a benchmark lists hard scenes only (mem_maniskill.eval.hardness.hard_seeds)"
        )


def read_suite(out: Path) -> Suite:
    """The suite recorded in results folder `out` (OUT/suite.json)."""
    path = Path(out) / "suite.json"
    if not path.is_file():
        raise ValueError(f"{out}: no suite.json; not a results folder of `mem eval-planning`")
    return Suite.from_json(json.loads(path.read_text()))


def folder_suite(out: Path, suite: Suite) -> Suite:
    """The suite that results folder `out` holds once `suite` has run in it: `suite` with
    the methods and scenes recorded there before added (in their order, then the new ones),
    so that `mem report` covers every method the folder has gained."""
    if not (Path(out) / "suite.json").is_file():
        return suite
    old = read_suite(out)
    methods = tuple(dict.fromkeys((*old.methods, *suite.methods)))
    seeds = list(dict.fromkeys((*old.seeds, *suite.seeds)))
    return replace(suite, methods=methods, seeds=seeds, trials=max(old.trials, suite.trials))


def check_folder(out: Path, suite: Suite) -> None:
    """Refuse a results folder written by another suite (or by an eval-planning without
    suite.json); a folder of the same suite may gain methods, scenes and trials."""
    if (out / "suite.json").is_file():
        old = read_suite(out).name
        if old != suite.name:
            raise ValueError(
                f"out={out}: holds results of suite {old!r}, this is suite {suite.name!r}; "
                "use another --out"
            )
    elif out.is_dir() and next(out.rglob("summary.json"), None) is not None:
        raise ValueError(f"out={out}: holds episodes without a suite.json; use another --out")


def _moved_to_push_config() -> dict[tuple[str, str], object]:
    """(sampler, field) -> value of the episode fields that are now the robot's `PushConfig`
    (one field each): older summaries recorded them under the samplers' configs."""
    p = PushConfig()
    limits = {"min_length": p.min_length, "max_length": p.max_length}
    return {
        **{("random_push", k): v for k, v in limits.items()},
        ("random_push", "tool_width"): p.tool_width,
        **{("informed", k): v for k, v in limits.items()},
        ("informed", "tool_half_extent"): [p.tool_width / 2, p.tool_ahead],
    }


ADDED_EPISODE_FIELDS = {"post_push_occupancy": "model", "post_push_forget": None}
"""Episode fields added after results were recorded, with the value that matches how those
episodes ran."""


def upgrade_recorded(config: dict) -> dict:
    """A summary's recorded config without the moved fields whose values are the push
    config's, with the shipped NBV policies as None (their default) instead of a checkout's
    path, and with fields added since at the value they ran with: episodes run before these
    changes still count as the same config."""
    episode = {
        k: dict(v) if isinstance(v, dict) else v for k, v in config.get("episode", {}).items()
    }
    for key, value in ADDED_EPISODE_FIELDS.items():
        episode.setdefault(key, value)
    for (sampler, key), value in _moved_to_push_config().items():
        part = episode.get(sampler)
        if isinstance(part, dict) and key in part and part[key] == value:
            del part[key]
    for key, name in (("policy", "nbv_sac.zip"), ("privileged_policy", "nbv_sac_privileged.zip")):
        # Recorded as the shipped file's path in some checkout before the default became None.
        if str(episode.get(key, "")).endswith(f"assets/weights/{name}"):
            episode[key] = None
    return {**config, "episode": episode} if "episode" in config else config


def config_difference(recorded: dict, current: dict, prefix: str = "") -> str | None:
    """The first field (dotted path) in which two recorded configs differ, with both values."""
    for k in sorted(set(recorded) | set(current)):
        a, b = recorded.get(k), current.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            diff = config_difference(a, b, f"{prefix}{k}.")
            if diff:
                return diff
        elif a != b:
            return f"{prefix}{k}: {a!r} recorded, {b!r} now"
    return None


def pending_episodes(out: Path, suite: Suite, rerun_changed: bool = False) -> list[EpisodeKey]:
    """The suite's episodes still to run: those without summary.json, and (`rerun_changed`)
    those recorded with another config; without it a changed config is a ValueError."""
    todo, changed = [], []
    for key in suite.episodes():
        path = key.folder(out) / "summary.json"
        if not path.is_file():
            todo.append(key)
            continue
        recorded = upgrade_recorded(json.loads(path.read_text())["config"])
        diff = config_difference(recorded, suite.episode_config(key))
        if diff and rerun_changed:
            todo.append(key)
        elif diff:
            changed.append(f"{key} ({diff})")
    if changed:
        raise ValueError(
            f"out={out}: {len(changed)} finished episodes were run with another config, e.g. "
            f"{changed[0]}; use another --out, or --rerun-changed to run them again"
        )
    return todo
