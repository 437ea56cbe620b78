"""Benchmark suites: methods x scenes x trials at one budget and one episode config.

A suite is a YAML file (`tasks/benchmark/paper.yaml`, `quick.yaml`) or the flags of
`mem eval-planning`. Its results folder holds OUT/suite.json (the suite, its settings and the
folder layout's `RESULTS_SCHEMA`) and one folder per episode, OUT/<method>/<seed>/<trial>/,
whose summary.json records the episode's full config. The checks here keep a folder to one
suite with one set of settings, and each episode to the config it was run with.
"""

from __future__ import annotations

import copy
from collections import Counter
from dataclasses import dataclass, field, replace
from functools import cache
from pathlib import Path
from typing import Any

import yaml

from mem_maniskill.eval.episode import check_budget, check_inputs, weights_files
from mem_maniskill.eval.provenance import sha256
from mem_maniskill.fileio import config_from_dict, config_json, read_json, read_jsonl
from mem_maniskill.planning.loop import EpisodeConfig, get_method
from mem_maniskill.planning.records import StepRecord

RESULTS_SCHEMA = 1
"""Version of a results folder's layout and records (OUT/suite.json, the episodes' files):
a folder of another version is refused, never read as this one."""
SETTINGS = ("trials", "budget", "hard_scenes", "episode")
"""What every episode of a results folder shares (with the weights each method loads)."""


@dataclass
class SuiteFile:
    """The keys of a suite YAML, each optional: what it leaves out comes from the flags of
    `mem eval-planning` (a key set both ways is refused)."""

    methods: tuple[str, ...] | None = None
    seeds: str | tuple[int, ...] | None = None
    """'A-B' inclusive, 'A,B,C', or a list of seeds."""
    trials: int | None = None
    budget: int | None = None
    hard_scenes: bool = False
    episode: dict[str, Any] | None = None
    """`EpisodeConfig` fields (nested mappings for nested configs)."""


def read_suite_file(path: Path) -> SuiteFile:
    """A suite YAML, every key checked against its type (`config_from_dict`): errors name the
    file, the key and what is allowed."""
    try:
        data = yaml.safe_load(Path(path).read_text())
        return config_from_dict(SuiteFile, {} if data is None else data)
    except (ValueError, yaml.YAMLError) as e:
        raise ValueError(f"{path}: {' '.join(str(e).split())}") from e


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

    def validate(self, hardness_cache: Path | None = None) -> None:
        """ValueError naming the field for anything that cannot run, before any episode:
        names, counts, the budget, the episode config, every weights file the methods load
        and the device. `hardness_cache`: the JSON file that keeps the hardness verdicts of
        the seeds (`eval.hardness.hardness_records`), so that a resumed run does not measure
        them again."""
        if not self.methods or not self.seeds:
            raise ValueError(f"methods={self.methods}, seeds={self.seeds}: both must be non-empty")
        for m in self.methods:
            get_method(m)
        _unique("methods", self.methods)
        _unique("seeds", self.seeds)
        if any(s < 0 for s in self.seeds):
            raise ValueError(f"seeds: {[s for s in self.seeds if s < 0]}: must be >= 0")
        if self.trials < 1:
            raise ValueError(f"trials={self.trials}: must be >= 1")
        check_budget(self.budget)
        self.episode.validate()
        check_inputs(self.methods, self.episode)
        if self.hard_scenes:
            _check_hard(self.seeds, hardness_cache)

    def episodes(self) -> list[EpisodeKey]:
        """All episodes, trial by trial and scene by scene (a partial run has whole scenes);
        a method without random choices (`Method.seeded`) runs trial 0 only."""
        return [
            EpisodeKey(m, s, t)
            for t in range(self.trials)
            for s in self.seeds
            for m in self.methods
            if t == 0 or get_method(m).seeded
        ]

    def weights(self, method: str) -> dict[str, str]:
        """Digests of the files an episode of `method` loads, by their config field (new
        default weights make another config)."""
        return {k: _digest(p) for k, p in weights_files(method, self.episode).items()}

    def weights_files(self) -> list[Path]:
        """Every weights file the suite's methods load, once each."""
        files = (p for m in self.methods for p in weights_files(m, self.episode).values())
        return list(dict.fromkeys(files))

    def episode_config(self, key: EpisodeKey) -> dict:
        """The full config of an episode as recorded in its summary.json ("config")."""
        return {
            "method": key.method,
            "seed": key.seed,
            "trial": key.trial,
            "budget": self.budget,
            "episode": config_json(self.episode),
            "weights": self.weights(key.method),
        }

    def to_json(self) -> dict:
        """OUT/suite.json: the suite, the weights of each method and the layout's version."""
        weights = {m: self.weights(m) for m in self.methods}
        return {"schema": RESULTS_SCHEMA, **config_json(self), "weights": weights}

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


def _unique(name: str, values) -> None:
    twice = [v for v, n in Counter(values).items() if n > 1]
    if twice:
        raise ValueError(f"{name}: {twice} listed more than once; list each once")


@cache
def _digest(path: Path) -> str:
    return sha256(path)[:16] if path.is_file() else "missing"


def _check_hard(seeds: list[int], cache: Path | None = None) -> None:
    """ValueError listing the seeds that fail the hardness filter (a hard scene has more than
    3 objects no view of the fixed set sees): benchmark scenes are hard ones only. The
    verdicts are read from and written to `cache` (measured once per seed and task)."""
    from mem_maniskill.eval.hardness import hardness_records

    soft = [h for h in hardness_records(seeds, cache=cache) if not h.hard]
    if soft:
        listed = ", ".join(f"{h.seed} ({h.hidden_objects} hidden objects)" for h in soft)
        raise ValueError(
            f"seeds: {listed} fail the hardness filter (more than 3 objects no fixed view sees); "
            "a benchmark lists hard scenes only (mem_maniskill.eval.hardness.hard_seeds)"
        )


def _recorded(out: Path) -> dict | None:
    """OUT/suite.json as written, its schema checked (None: the folder has none)."""
    path = Path(out) / "suite.json"
    if not path.is_file():
        return None
    data = read_json(path)
    schema = data.get("schema") if isinstance(data, dict) else None
    if schema != RESULTS_SCHEMA:
        raise ValueError(
            f"{path}: results schema {schema!r}, this version of the package reads schema "
            f"{RESULTS_SCHEMA} only; write new results into another --out"
        )
    return data


def read_suite(out: Path) -> Suite:
    """The suite recorded in results folder `out` (OUT/suite.json)."""
    data = _recorded(out)
    if data is None:
        raise ValueError(f"{out}: no suite.json; not a results folder of `mem eval-planning`")
    try:
        return Suite.from_json(data)
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{Path(out) / 'suite.json'}: not a suite record ({e!r})") from e


def folder_suite(out: Path, suite: Suite) -> Suite:
    """The suite that results folder `out` holds once `suite` has run in it: `suite` with
    the methods and scenes recorded there before added (in their order, then the new ones),
    so that `mem report` covers every method the folder has gained."""
    if _recorded(out) is None:
        return suite
    old = read_suite(out)
    methods = tuple(dict.fromkeys((*old.methods, *suite.methods)))
    seeds = list(dict.fromkeys((*old.seeds, *suite.seeds)))
    return replace(suite, methods=methods, seeds=seeds)


def check_folder(out: Path, suite: Suite, rerun_changed: bool = False) -> None:
    """Refuse a results folder written by another suite, with other settings (trials,
    budget, hard_scenes, the episode config, the weights of a method it holds) unless
    `rerun_changed`, or by an eval-planning without suite.json. A folder keeps one suite's
    settings; it may gain scenes and methods (run with those settings)."""
    recorded = _recorded(out)
    if recorded is None:
        if out.is_dir() and next(out.rglob("summary.json"), None) is not None:
            raise ValueError(f"out={out}: holds episodes without a suite.json; use another --out")
        return
    if recorded.get("name") != suite.name:
        raise ValueError(
            f"out={out}: holds results of suite {recorded.get('name')!r}, this is suite "
            f"{suite.name!r}; use another --out"
        )
    both = tuple(m for m in suite.methods if m in recorded.get("weights", {}))
    diff = config_difference(_settings(recorded, both), _settings(suite.to_json(), both))
    if diff and not rerun_changed:
        raise ValueError(
            f"out={out}: holds suite {suite.name!r} run with other settings ({diff}); a results "
            "folder keeps one budget, trial count, episode config and set of weights, and may "
            "only gain scenes and methods: use another --out, or --rerun-changed to run all "
            "its episodes again with these settings"
        )


def _settings(suite_json: dict, methods: tuple[str, ...]) -> dict:
    """The shared settings of a suite.json, with the weights of `methods`; an episode config
    recorded before a field existed reads with that field's default."""
    weights = {m: suite_json.get("weights", {}).get(m) for m in methods}
    return {**_with_defaults({k: suite_json.get(k) for k in SETTINGS}), "weights": weights}


ADDED_FIELDS: dict[str, object] = {
    "rollout_veto": False,
    "veto_next": False,
    "post_push_rollout.veto_margin": 0.0,
    "post_push_rollout.veto_members": 1,
}
"""Episode config fields (dotted) added with a default that is not what episodes recorded
before them did, and the value those episodes ran with."""


def _with_defaults(config: dict) -> dict:
    """`config` with its "episode" config read back: a field added after it was recorded
    reads with what the episode ran with (`ADDED_FIELDS`), or else with its default (and is
    then the same setting as that default now)."""
    if not isinstance(config.get("episode"), dict):
        return config
    recorded = copy.deepcopy(config["episode"])
    for dotted, value in ADDED_FIELDS.items():
        *parents, name = dotted.split(".")
        node = recorded
        for key in parents:
            node = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.setdefault(name, value)
    episode = config_from_dict(EpisodeConfig, recorded, "episode.")
    return {**config, "episode": config_json(episode)}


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


@dataclass
class FinishedEpisode:
    """An episode's files as recorded: summary.json and its steps."""

    summary: dict
    steps: list[StepRecord]


def finished_episode(folder: Path) -> FinishedEpisode | None:
    """The episode recorded in `folder`, or None when it has not finished (no summary.json).
    A ValueError naming the file when its files are broken (truncated or unreadable JSON, a
    summary without config, fewer or more steps than the summary counts): such an episode is
    not finished, and `mem eval-planning` runs it again."""
    path = folder / "summary.json"
    if not path.is_file():
        return None
    summary = read_json(path)
    if not isinstance(summary, dict) or "config" not in summary or "steps" not in summary:
        raise ValueError(f"{path}: not an episode summary (no config or step count)")
    steps_path = folder / "steps.jsonl"
    if not steps_path.is_file():
        raise ValueError(f"{steps_path}: missing beside its summary.json")
    try:
        steps = [StepRecord.from_json(d) for d in read_jsonl(steps_path)]
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{steps_path}: {e}") from e
    if len(steps) != summary["steps"]:
        raise ValueError(
            f"{steps_path}: {len(steps)} steps, its summary.json counts {summary['steps']}"
        )
    return FinishedEpisode(summary, steps)


@dataclass
class Pending:
    """The episodes a run of a suite still has to run."""

    todo: list[EpisodeKey]
    broken: list[str] = field(default_factory=list)
    """Why each finished-looking episode among `todo` is not finished (its file, what)."""


def pending_episodes(out: Path, suite: Suite, rerun_changed: bool = False) -> Pending:
    """The suite's episodes still to run: those not finished (none or broken files), and
    with `rerun_changed` those recorded with another config, of the suite and of every
    other method and scene of the folder (the folder then holds one config); without it a
    changed config is a ValueError."""
    todo, broken, changed = [], [], []
    mine = set(suite.episodes())
    everything = folder_suite(out, suite).episodes() if rerun_changed else suite.episodes()
    for key in everything:
        try:
            done = finished_episode(key.folder(out))
        except ValueError as e:
            done, why = None, str(e)
        else:
            why = None
        if done is None:
            if key in mine:
                todo.append(key)
                broken += [why] if why else []
            continue
        diff = config_difference(_with_defaults(done.summary["config"]), suite.episode_config(key))
        if diff and rerun_changed:
            todo.append(key)
        elif diff:
            changed.append(f"{key} ({diff})")
    if changed:
        raise ValueError(
            f"out={out}: {len(changed)} finished episodes were run with another config, e.g. "
            f"{changed[0]}; use another --out, or --rerun-changed to run them again"
        )
    return Pending(todo, broken)
