"""`mem eval-planning`: a benchmark suite's episodes, resumable, locally or on Ray -> `mem report`.

Every (method, scene, trial) episode of the suite (`mem_maniskill.eval.suite`) runs in a
worker process (one env each) or as a Ray task (`ray`: one CPU each); the driver writes each
finished one to OUT/<method>/<seed>/<trial>/steps.jsonl and summary.json (atomically, the
summary last, with the episode's full config), so a killed or interrupted run (Ctrl-C: the
episodes in flight end at once) loses at most the episodes in flight and a rerun of the same
command does the rest, whichever backend ran the others. Everything is checked before an
episode runs (the seeds' hardness verdicts are kept in OUT/hardness.json, so that a rerun
does not measure them again); the folder belongs to one run at a time (OUT/.lock) and keeps
one suite's settings. OUT/provenance.json records what ran, OUT/eval.log gets a line per finished
episode. At the end, `report` writes the tables and curves.
"""

from __future__ import annotations

import json
import socket
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tqdm import tqdm

from mem_maniskill.eval.belief_eval import parse_seeds
from mem_maniskill.eval.episode import scored_episode
from mem_maniskill.eval.provenance import write_provenance
from mem_maniskill.eval.report import report
from mem_maniskill.eval.suite import (
    EpisodeKey,
    Suite,
    check_folder,
    folder_suite,
    pending_episodes,
    read_suite_file,
)
from mem_maniskill.fileio import (
    config_from_dict,
    config_json,
    output_lock,
    write_json_atomic,
    write_text_atomic,
)
from mem_maniskill.parallel import WorkerDied, connect_ray, unordered_map
from mem_maniskill.planning.loop import METHODS, EpisodeConfig
from mem_maniskill.planning.records import StepRecord

HARDNESS_CACHE = "hardness.json"
"""OUT's cache of the hardness verdicts of a `hard_scenes` suite's seeds."""


@dataclass
class EvalPlanningConfig:
    """`mem eval-planning`: a suite of methods x scenes x trials, resumable, then the report."""

    methods: tuple[str, ...] = tuple(METHODS)
    seeds: str = "200000-200005"
    """Test scenes, 'A-B' inclusive or 'A,B,C'."""
    trials: int = 1
    """Episodes per (method, scene), each with its own seed of the random choices."""
    budget: int = 40
    out: Path = Path("runs/eval_planning")
    workers: int = 2
    """Worker processes (or the CPUs of a `--ray local` instance)."""
    threads: int = 1
    """Torch threads per worker."""
    suite: Path | None = None
    """YAML suite (tasks/benchmark/quick.yaml, paper.yaml) whose keys replace the fields of
    the same name (methods, seeds, trials, budget, episode.*) and add hard_scenes."""
    ray: str | None = None
    """Run each episode as a Ray task: a cluster address, 'auto' (the cluster `ray start`
    runs here) or 'local' (a private instance with `workers` CPUs)."""
    rerun_changed: bool = False
    """Let these settings replace the folder's: every finished episode of the folder (of
    any of its methods and scenes) recorded with another config runs again (else: refuse)."""
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)

    def resolve(self) -> Suite:
        """The suite to run: the YAML's keys over these fields (a key given both ways is a
        ValueError), or these fields alone."""
        if self.suite is None:
            return Suite(
                "cli", self.methods, parse_seeds(self.seeds), self.trials, self.budget, self.episode
            )
        data = read_suite_file(self.suite)
        defaults = EvalPlanningConfig()
        given = {}
        for key in ("methods", "seeds", "trials", "budget"):
            value = getattr(data, key)
            if value is not None and getattr(self, key) != getattr(defaults, key):
                raise ValueError(
                    f"{key}: given both as a flag and in the suite {self.suite}; use one"
                )
            given[key] = getattr(self, key) if value is None else value
        seeds = given["seeds"]
        return Suite(
            Path(self.suite).stem,
            tuple(given["methods"]),
            parse_seeds(seeds) if isinstance(seeds, str) else list(seeds),
            given["trials"],
            given["budget"],
            _episode_over(self.episode, data.episode or {}, self.suite),
            data.hard_scenes,
        )


def _episode_over(flags: EpisodeConfig, suite: dict, path: Path) -> EpisodeConfig:
    """The suite's episode settings over the flags' (a field set both ways: ValueError)."""
    given, default = _leaves(config_json(flags)), _leaves(config_json(EpisodeConfig()))
    for key in _leaves(suite):
        if key in given and given[key] != default[key]:
            raise ValueError(f"episode.{key}: given both as a flag and in the suite {path}")
    try:
        return config_from_dict(EpisodeConfig, _merge(config_json(flags), suite), "episode.")
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from e


def _leaves(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_leaves(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
    return out


def _merge(base: dict, over: dict) -> dict:
    return {
        k: _merge(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
        for k, v in {**base, **over}.items()
    }


@dataclass(frozen=True)
class EpisodeJob:
    """What a worker needs to run one episode."""

    key: EpisodeKey
    budget: int
    episode: EpisodeConfig
    threads: int


@dataclass
class EpisodeResult:
    """A finished episode as the worker returns it: the driver writes its files."""

    key: EpisodeKey
    steps: list[StepRecord]
    summary: dict
    seconds: float
    host: str


def run_job(job: EpisodeJob) -> EpisodeResult:
    """Run one episode in this process (its own env) with `job.threads` torch threads."""
    torch.set_num_threads(job.threads)
    t0 = time.perf_counter()
    k = job.key
    log = scored_episode(k.seed, k.method, job.budget, job.episode, trial=k.trial)
    return EpisodeResult(k, log.steps, log.summary, time.perf_counter() - t0, socket.gethostname())


def write_episode(out: Path, result: EpisodeResult, config: dict) -> None:
    """steps.jsonl, then summary.json (with `config`, the wall time and the host), each
    atomically: an episode with a summary.json is complete."""
    folder = result.key.folder(out)
    folder.mkdir(parents=True, exist_ok=True)
    write_text_atomic(
        folder / "steps.jsonl", "".join(json.dumps(s.to_json()) + "\n" for s in result.steps)
    )
    summary = {**result.summary, "seconds": round(result.seconds, 2), "host": result.host}
    write_json_atomic(folder / "summary.json", {**summary, "config": config})


def evaluate(cfg: EvalPlanningConfig) -> dict:
    """Check everything, run the suite's missing episodes, then `report` all of them.
    Interrupted (Ctrl-C), it keeps the finished episodes and exits with status 130."""
    suite = cfg.resolve()
    suite.validate(hardness_cache=Path(cfg.out) / HARDNESS_CACHE)
    if cfg.workers < 1 or cfg.threads < 1:
        raise ValueError(f"workers={cfg.workers}, threads={cfg.threads}: both must be >= 1")
    out = Path(cfg.out)
    if cfg.ray is not None:
        connect_ray(cfg.ray, cfg.workers)
    with output_lock(out):
        check_folder(out, suite, cfg.rerun_changed)
        pending = pending_episodes(out, suite, cfg.rerun_changed)
        write_provenance(out, suite.weights_files())
        write_json_atomic(out / "suite.json", folder_suite(out, suite).to_json())
        _run(out, suite, pending.todo, pending.broken, cfg)
        return report(out)


def _run(
    out: Path, suite: Suite, todo: list[EpisodeKey], broken: list[str], cfg: EvalPlanningConfig
) -> None:
    total = len(set(suite.episodes()) | set(todo))  # --rerun-changed: others of the folder
    jobs = [EpisodeJob(k, suite.budget, suite.episode, cfg.threads) for k in todo]
    backend = f"ray {cfg.ray}" if cfg.ray else f"{cfg.workers} workers"
    with (
        (out / "eval.log").open("a") as log,
        tqdm(
            total=total,
            initial=total - len(todo),
            desc=f"eval-planning {suite.name}",
            unit="episode",
        ) as bar,
    ):
        for why in broken:
            _log(log, f"not finished, runs again: {why}")
        _log(log, f"suite {suite.name}: {len(todo)} of {total} episodes to run on {backend}")
        try:
            _write_results(out, suite, jobs, cfg, log, bar)
        except KeyboardInterrupt:
            left = total - bar.n
            _log(log, f"interrupted: {bar.n} of {total} episodes finished, {left} to run")
            print(
                f"eval-planning: interrupted; the {bar.n} finished episodes of {out} are kept, "
                f"a rerun of the same command runs the other {left}",
                file=sys.stderr,
            )
            raise SystemExit(130) from None


def _write_results(out: Path, suite: Suite, jobs: list[EpisodeJob], cfg, log, bar) -> None:
    """Each episode's files as it finishes, a log line and the progress bar with it."""
    total = bar.total
    for res in _episodes(jobs, cfg, log):
        write_episode(out, res, suite.episode_config(res.key))
        bar.update(1)
        bar.set_postfix(last=str(res.key))
        s = res.summary
        _log(
            log,
            f"{res.key}: {s['steps']} steps ({s['terminated']}), occ mIoU "
            f"{s['final_occ_miou']}, sem mIoU {s['final_sem_miou']}, {s['num_pushes']} "
            f"pushes, {res.seconds:.0f} s on {res.host} [{bar.n}/{total}]",
        )


def _episodes(jobs: list[EpisodeJob], cfg: EvalPlanningConfig, log) -> Iterator[EpisodeResult]:
    """The jobs' results as they finish; a worker that dies names the episodes it took with it."""
    try:
        yield from unordered_map(run_job, jobs, cfg.workers, cfg.ray, max_tasks_per_worker=4)
    except WorkerDied as e:
        lost = ", ".join(str(jobs[i].key) for i in e.unfinished)
        _log(log, f"worker died; unfinished: {lost}")
        raise RuntimeError(f"{e}: {lost}; finished episodes are kept, a rerun resumes") from e


def _log(file, line: str) -> None:
    file.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {line}\n")
    file.flush()
