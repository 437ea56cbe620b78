"""A benchmark's per-episode summaries and the statistics its results page shows.

`load_summaries` reads a results folder of `mem eval-planning` into `Summaries`: for each
finished episode the mIoU after every step, the kind of every action, the pushing cost and
the mean timings, plus the run's provenance (OUT/provenance.json). A results page is computed
from these alone (`tables`), so its committed summaries file rewrites it exactly.

Uncertainty is reported the way RL benchmarks report it (Agarwal et al. 2021, rliable): every
mean comes with a stratified bootstrap 95 % confidence interval (resample the scenes, then the
trials within each drawn scene), and each method is compared with the view-only baseline
paired by scene, where most of the variance (the scene) cancels.
"""

from __future__ import annotations

import json
import re
import shlex
import warnings
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import MISSING, asdict, dataclass, fields, replace
from functools import partial
from pathlib import Path

import numpy as np
import yaml

from mem_maniskill.envs.config import tasks_dir
from mem_maniskill.eval.provenance import PROVENANCE
from mem_maniskill.eval.suite import EpisodeKey, Suite, finished_episode, read_suite
from mem_maniskill.fileio import config_from_dict, read_json
from mem_maniskill.planning.loop import METHODS, get_method
from mem_maniskill.planning.records import StepRecord

SCHEMA = 1
"""Version of the summaries file (NAME.json) and of OUT/provenance.json."""
BASELINES = ("pomdp-cnabu-view", "rl-cnabu-view")
"""The view-only methods a page may pair the others with, scene by scene: the first one the
results hold (RL-CNABU-View where they have no POMDP-CNABU-View, e.g. RL-CNABU-Push against
the policy's own views)."""
BASELINE = BASELINES[0]
CHECKPOINT_STEPS = (10, 20, 40)
"""Steps at which the page also shows the maps, where the budget goes beyond them."""
RECOVERY_VIEWS = 3
"""A push's recovery: the map this many views after it against the map just before it."""
ANALYSIS_MARKERS = ("oracle", "privileged")
"""A method whose name holds one of these is an analysis mode (it uses what a robot lacks)."""
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


@dataclass(frozen=True)
class BootstrapConfig:
    """The confidence intervals' bootstrap, fixed so that a page is reproducible."""

    seed: int = 0
    resamples: int = 2000

    def validate(self) -> None:
        if self.seed < 0 or self.resamples < 100:
            raise ValueError(
                f"bootstrap seed={self.seed}, resamples={self.resamples}: the seed must be "
                ">= 0 and resamples >= 100 (fewer make the 2.5/97.5 percentiles noise)"
            )


@dataclass(frozen=True)
class Estimate:
    """A mean with its 95 % bootstrap confidence interval over `n` values."""

    mean: float
    low: float
    high: float
    n: int


def bootstrap_mean(
    groups: Sequence[np.ndarray], cfg: BootstrapConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, 2.5 %, 97.5 % percentile) of the pooled values of `groups`, stratified: each
    resample draws as many groups (scenes) as there are, with replacement, then within each
    drawn group as many values (trials, pushes) as it holds, with replacement.

    groups: one array [n_g, ...] per group (n_g >= 1); trailing dimensions (e.g. the steps of
    a curve) get an estimate each. A fresh generator seeded with `cfg.seed` makes every call
    reproducible and independent of the others."""
    arrays = [np.asarray(g, dtype=np.float64) for g in groups]
    counts = np.array([len(a) for a in arrays])
    tail = arrays[0].shape[1:]
    values = np.zeros((len(arrays), counts.max(), *tail))
    for i, a in enumerate(arrays):
        values[i, : len(a)] = a
    rng = np.random.default_rng(cfg.seed)
    drawn = rng.integers(0, len(arrays), (cfg.resamples, len(arrays)))  # [R, S]
    n = counts[drawn][..., None]  # [R, S, 1]
    within = (rng.random((*drawn.shape, counts.max())) * n).astype(np.int64)  # [R, S, N]
    keep = (np.arange(counts.max()) < n).reshape(*within.shape, *(1,) * len(tail))
    means = (values[drawn[..., None], within] * keep).sum((1, 2)) / keep.sum((1, 2))
    low, high = np.percentile(means, [2.5, 97.5], axis=0)
    return np.concatenate(arrays).mean(0), low, high


def estimate(groups: Sequence[Sequence[float]], cfg: BootstrapConfig) -> Estimate | None:
    """`bootstrap_mean` of scalar values by group (empty groups dropped); None without any."""
    kept = [np.asarray(g, dtype=np.float64) for g in groups if len(g)]
    if not kept:
        return None
    mean, low, high = (round(float(v), 5) for v in bootstrap_mean(kept, cfg))
    return Estimate(mean, low, high, sum(len(g) for g in kept))


@dataclass
class Provenance:
    """What ran (OUT/provenance.json of `mem eval-planning`): enough to reproduce a page."""

    schema: int
    commit: str | None
    """The checkout's HEAD (None: not run from a git checkout)."""
    dirty: bool | None
    """Tracked files differed from `commit` (None: unknown)."""
    command: str
    machine: str
    python: str
    torch: str
    weights: dict[str, str]
    """Weight file -> sha256."""
    resumed: list | None = None
    """The later runs that resumed the folder, as recorded (each with its "commit")."""

    @classmethod
    def from_json(cls, data: dict, where: str) -> Provenance:
        """The record of `data` (its known keys; a list command is joined as a shell line)."""
        known = {f.name for f in fields(cls)}
        data = {k: v for k, v in data.items() if k in known}
        if isinstance(data.get("command"), list):
            data["command"] = shlex.join(map(str, data["command"]))
        if data.get("schema") != SCHEMA:
            raise ValueError(f"{where}: schema {data.get('schema')!r}; this version reads {SCHEMA}")
        return _record(cls, data, where)


def read_provenance(out: Path) -> Provenance | None:
    """OUT/provenance.json, or None when the run did not record one."""
    path = Path(out) / PROVENANCE
    if not path.is_file():
        return None
    return Provenance.from_json(read_json(path), str(path))


@dataclass
class EpisodeSummary:
    """What the page needs of one finished episode."""

    method: str
    seed: int
    trial: int
    actions: str
    """One letter per step: v a view, x a failed attempt at one (nothing reachable), P an
    executed push, p a push the planner refused."""
    occ_miou: list[float]
    """Occupancy mIoU after each step."""
    sem_miou: list[float]
    num_pushes: int
    falls: int
    """Objects that fell or tipped over in the episode's pushes."""
    collision: bool
    displacement_m: float
    """Displacement of all objects over the episode (the paper's mAD)."""
    view_selection_s: float
    """Mean over the episode's steps."""
    push_selection_s: float | None
    """Mean over the steps that selected a push; None when none did."""
    iteration_s: float
    terminated: str


def episode_summary(key: EpisodeKey, summary: dict, steps: list[StepRecord]) -> EpisodeSummary:
    """The summary of one episode's summary.json and steps.jsonl records."""
    if not steps or any(s.sem_miou is None or s.occ_miou is None for s in steps):
        raise ValueError(f"episode {key}: steps without map metrics; not a scored episode")
    events = [s.events for s in steps if s.events is not None]

    def letter(s: StepRecord) -> str:
        if s.kind == "view":
            return "v" if s.reached else "x"
        return "P" if s.events and s.events.executed else "p"

    def seconds(k: str) -> float | None:
        return None if summary[k] is None else round(float(summary[k]), 4)

    return EpisodeSummary(
        method=key.method,
        seed=key.seed,
        trial=key.trial,
        actions="".join(letter(s) for s in steps),
        occ_miou=[round(s.occ_miou, 4) for s in steps],
        sem_miou=[round(s.sem_miou, 4) for s in steps],
        num_pushes=int(summary["num_pushes"]),
        falls=sum(len(e.fell) + len(e.tipped) for e in events),
        collision=bool(summary["collision"]),
        displacement_m=round(float(summary["displacement_m"]), 4),
        view_selection_s=seconds("view_selection_s"),
        push_selection_s=seconds("push_selection_s"),
        iteration_s=seconds("iteration_s"),
        terminated=str(summary["terminated"]),
    )


@dataclass
class Summaries:
    """A results page's data (NAME.json): the suite, the bootstrap settings, the run's
    provenance and one `EpisodeSummary` per finished episode."""

    schema: int
    name: str
    """The page's name: NAME.md, NAME.json, NAME/*.png."""
    suite: str
    methods: list[str]
    """The suite's methods, in its order."""
    pushing: list[str]
    """Those of `methods` that push."""
    seeds: list[int]
    trials: int
    budget: int
    total: int
    """Episodes in the suite (finished or not)."""
    bootstrap: BootstrapConfig
    provenance: Provenance | None
    episodes: list[EpisodeSummary]

    def text(self) -> str:
        """The summaries file: indented JSON, one line per episode (diffs stay readable)."""
        head = asdict(replace(self, episodes=[]))
        del head["episodes"]
        lines = ",\n".join("  " + json.dumps(asdict(e)) for e in self.episodes)
        return json.dumps(head, indent=1)[:-2] + f',\n "episodes": [\n{lines}\n ]\n}}\n'

    @classmethod
    def from_json(cls, data: dict, where: str) -> Summaries:
        """The summaries of a NAME.json; ValueError naming the file and key when malformed."""
        if not isinstance(data, dict) or data.get("schema") != SCHEMA:
            got = data.get("schema") if isinstance(data, dict) else data
            raise ValueError(f"{where}: schema {got!r}; this version reads {SCHEMA}")
        head = {k: v for k, v in data.items() if k not in ("provenance", "episodes")}
        s = _record(cls, {**head, "provenance": None, "episodes": []}, where)
        prov = data.get("provenance")
        episodes = data.get("episodes")
        if not isinstance(episodes, list):
            raise ValueError(f"{where}: episodes: expected a list")
        s.provenance = None if prov is None else Provenance.from_json(prov, f"{where}: provenance")
        s.episodes = [
            _record(EpisodeSummary, e, f"{where}: episodes[{i}]") for i, e in enumerate(episodes)
        ]
        check_name(s.name)
        return s


def read_summaries(path: Path) -> Summaries:
    """The summaries file at `path` (a results page's NAME.json)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"summaries={path}: no such file")
    return Summaries.from_json(read_json(path), str(path))


def _record(cls: type, data: dict, where: str):
    """The dataclass `cls` of `data`: every field without a default present, types checked."""
    required = [
        f.name
        for f in fields(cls)
        if f.default is MISSING and f.default_factory is MISSING and f.name not in data
    ]
    if required:
        raise ValueError(f"{where}: missing keys {required}")
    try:
        return config_from_dict(cls, data)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


def check_name(name: str) -> None:
    """A page name is a plain file name (it names NAME.md, NAME.json and the folder NAME/)."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ValueError(f"name={name!r}: allowed letters, digits, '_', '-' and '.' (a file name)")


def check_suite(suite: Suite, where: Path) -> None:
    """The suite.json fields a report turns into folder names: registered method names, seeds
    and trials as numbers (a name such as '../x' must not lead out of the results folder)."""
    for m in suite.methods:
        if not isinstance(m, str) or m not in METHODS:
            raise ValueError(
                f"{where}: methods: {m!r} is not a method; allowed {', '.join(METHODS)}"
            )
    if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in suite.seeds):
        raise ValueError(f"{where}: seeds: {suite.seeds!r}; expected integers >= 0")
    if isinstance(suite.trials, bool) or not isinstance(suite.trials, int) or suite.trials < 1:
        raise ValueError(f"{where}: trials: {suite.trials!r}; expected an integer >= 1")


def load_summaries(
    out: Path, name: str | None = None, bootstrap: BootstrapConfig | None = None
) -> Summaries:
    """The summaries of results folder `out`'s finished episodes (those with a summary.json);
    `name` defaults to the suite's."""
    out = Path(out)
    suite = read_suite(out)
    check_suite(suite, out / "suite.json")
    name = suite.name if name is None else name
    check_name(name)
    episodes = []
    for key in suite.episodes():
        try:
            done = finished_episode(key.folder(out))
        except ValueError as e:  # damaged files: not finished (eval-planning runs it again)
            warnings.warn(f"left out: {e}", stacklevel=2)
            continue
        if done is not None:
            episodes.append(episode_summary(key, done.summary, done.steps))
    if not episodes:
        raise ValueError(f"out={out}: no finished episodes (no */*/*/summary.json) to report")
    return Summaries(
        schema=SCHEMA,
        name=name,
        suite=suite.name,
        methods=list(suite.methods),
        pushing=[m for m in suite.methods if get_method(m).pushes != "none"],
        seeds=list(suite.seeds),
        trials=suite.trials,
        budget=suite.budget,
        total=len(suite.episodes()),
        bootstrap=bootstrap or BootstrapConfig(),
        provenance=read_provenance(out),
        episodes=episodes,
    )


@dataclass
class PaperRow:
    """A method's values in the paper (Table II; Table I timings for two methods), [mean, std]."""

    occ_miou: list[float] | None = None
    sem_miou: list[float] | None = None
    mad_m: list[float] | None = None
    num_push: list[float] | None = None
    collision_pct: float | None = None
    view_selection_s: list[float] | None = None
    push_selection_s: list[float] | None = None
    iteration_s: list[float] | None = None


def paper_values(path: Path | None = None) -> dict[str, PaperRow]:
    """The paper's rows by our method names (tasks/benchmark/paper_values.yaml)."""
    data = yaml.safe_load(Path(path or tasks_dir() / "benchmark" / "paper_values.yaml").read_text())
    return {m: config_from_dict(PaperRow, v, f"{m}.") for m, v in data["methods"].items()}


@dataclass
class AtStep:
    """The maps after `step` actions (an episode that ended earlier: its last map)."""

    step: int
    occ_miou: Estimate
    sem_miou: Estimate


@dataclass
class MethodRow:
    """One method's line of the main table: means over scenes x trials with their CIs."""

    episodes: int
    scenes: int
    occ_miou: Estimate
    """At the end of the episode."""
    sem_miou: Estimate
    at_steps: list[AtStep]
    num_pushes: Estimate
    mad_m: Estimate
    collision_pct: Estimate
    view_selection_s: float
    """Seconds per step: the mean over episodes of each episode's mean."""
    push_selection_s: float | None
    iteration_s: float


@dataclass
class Paired:
    """A method minus the baseline per scene (each the mean over its trials), over scenes."""

    diff: Estimate
    higher: int
    """Scenes where the method is above the baseline."""
    lower: int


@dataclass
class PairedRow:
    scenes: int
    occ_miou: Paired
    sem_miou: Paired


@dataclass
class PushGain:
    """Where a pushing method's gain goes: what a push does to the semantic map at once and
    after the views that follow it, against the final gain over view-only."""

    pushes_per_episode: Estimate
    immediate_sem: Estimate | None
    """Sem. mIoU after the push step minus after the step before it, over executed pushes."""
    recovery_sem: Estimate | None
    """Sem. mIoU RECOVERY_VIEWS views after the push minus before it (pushes followed by as
    many views)."""
    final_gain_sem: Estimate | None
    """The paired sem. mIoU difference to the baseline (None without baseline episodes)."""


@dataclass
class Tables:
    """Everything the page's tables show."""

    methods: dict[str, MethodRow]
    """In the suite's order, methods with finished episodes only."""
    paired: dict[str, PairedRow]
    pushing: dict[str, PushGain]
    marks: list[int]
    """The steps of `MethodRow.at_steps`."""
    baseline: str = BASELINE
    """The view-only method of `paired` (`BASELINES`)."""


def is_analysis(method: str) -> bool:
    """An analysis mode (privileged information or an oracle), labelled wherever it appears."""
    return any(marker in method for marker in ANALYSIS_MARKERS)


def _by_scene(
    eps: list[EpisodeSummary], value: Callable[[EpisodeSummary], float]
) -> list[list[float]]:
    """`value` of each episode, grouped by scene (scenes and trials in a fixed order)."""
    groups: dict[int, list[float]] = defaultdict(list)
    for e in sorted(eps, key=lambda e: (e.seed, e.trial)):
        groups[e.seed].append(value(e))
    return [groups[s] for s in sorted(groups)]


def at_step(e: EpisodeSummary, curve: str, step: int) -> float:
    """The map metric `curve` after `step` actions (an episode that ended earlier: its last)."""
    values = getattr(e, curve)
    return values[min(step, len(values)) - 1]


def method_row(eps: list[EpisodeSummary], marks: list[int], cfg: BootstrapConfig) -> MethodRow:
    """The main table's numbers of one method's episodes."""

    def est(value: Callable[[EpisodeSummary], float]) -> Estimate:
        return estimate(_by_scene(eps, value), cfg)

    def mean(key: str) -> float | None:
        v = [getattr(e, key) for e in eps if getattr(e, key) is not None]
        return round(float(np.mean(v)), 4) if v else None

    return MethodRow(
        episodes=len(eps),
        scenes=len({e.seed for e in eps}),
        occ_miou=est(lambda e: e.occ_miou[-1]),
        sem_miou=est(lambda e: e.sem_miou[-1]),
        at_steps=[
            AtStep(
                k,
                est(partial(at_step, curve="occ_miou", step=k)),
                est(partial(at_step, curve="sem_miou", step=k)),
            )
            for k in marks
        ],
        num_pushes=est(lambda e: e.num_pushes),
        mad_m=est(lambda e: e.displacement_m),
        collision_pct=est(lambda e: 100.0 * e.collision),
        view_selection_s=mean("view_selection_s"),
        push_selection_s=mean("push_selection_s"),
        iteration_s=mean("iteration_s"),
    )


def paired_row(
    eps: list[EpisodeSummary], base: list[EpisodeSummary], cfg: BootstrapConfig
) -> PairedRow | None:
    """`eps` minus the baseline's episodes `base`, paired by scene; None without a common one."""

    def per_scene(group: list[EpisodeSummary], curve: str) -> dict[int, float]:
        by: dict[int, list[float]] = defaultdict(list)
        for e in group:
            by[e.seed].append(getattr(e, curve)[-1])
        return {s: float(np.mean(v)) for s, v in by.items()}

    def paired(curve: str) -> Paired:
        a, b = per_scene(eps, curve), per_scene(base, curve)
        d = np.array([a[s] - b[s] for s in sorted(set(a) & set(b))])
        return Paired(estimate([[x] for x in d], cfg), int((d > 0).sum()), int((d < 0).sum()))

    scenes = len({e.seed for e in eps} & {e.seed for e in base})
    if not scenes:
        return None
    return PairedRow(scenes, paired("occ_miou"), paired("sem_miou"))


def push_changes(e: EpisodeSummary) -> tuple[list[float], list[float]]:
    """(immediate, recovery) sem. mIoU changes of the episode's executed pushes: the push
    step's map minus the step's before it, and the map RECOVERY_VIEWS views later (when as
    many views follow within the episode) minus the one before the push."""
    immediate, recovery = [], []
    sem = e.sem_miou
    for i, kind in enumerate(e.actions):
        if kind != "P" or i == 0:
            continue
        immediate.append(sem[i] - sem[i - 1])
        after = e.actions[i + 1 : i + 1 + RECOVERY_VIEWS]
        if after == "v" * RECOVERY_VIEWS:
            recovery.append(sem[i + RECOVERY_VIEWS] - sem[i - 1])
    return immediate, recovery


def push_gain(
    eps: list[EpisodeSummary], paired: PairedRow | None, cfg: BootstrapConfig
) -> PushGain:
    """A pushing method's `PushGain`; the pushes' CIs resample scenes, then pushes within."""
    immediate: dict[int, list[float]] = defaultdict(list)
    recovery: dict[int, list[float]] = defaultdict(list)
    for e in sorted(eps, key=lambda e: (e.seed, e.trial)):
        now, later = push_changes(e)
        immediate[e.seed] += now
        recovery[e.seed] += later
    return PushGain(
        pushes_per_episode=estimate(_by_scene(eps, lambda e: e.num_pushes), cfg),
        immediate_sem=estimate([immediate[s] for s in sorted(immediate)], cfg),
        recovery_sem=estimate([recovery[s] for s in sorted(recovery)], cfg),
        final_gain_sem=None if paired is None else paired.sem_miou.diff,
    )


def checkpoint_steps(budget: int) -> list[int]:
    """The CHECKPOINT_STEPS before the budget (the final map is the budget's)."""
    return [k for k in CHECKPOINT_STEPS if k < budget]


def tables(s: Summaries) -> Tables:
    """The page's tables of summaries `s`."""
    by_method: dict[str, list[EpisodeSummary]] = defaultdict(list)
    for e in s.episodes:
        by_method[e.method].append(e)
    methods = [m for m in s.methods if by_method[m]]
    marks = checkpoint_steps(s.budget)
    baseline = next((b for b in BASELINES if by_method.get(b)), BASELINE)
    base = by_method.get(baseline, [])
    paired = {
        m: row
        for m in methods
        if m != baseline and (row := paired_row(by_method[m], base, s.bootstrap)) is not None
    }
    return Tables(
        methods={m: method_row(by_method[m], marks, s.bootstrap) for m in methods},
        paired=paired,
        pushing={
            m: push_gain(by_method[m], paired.get(m), s.bootstrap)
            for m in methods
            if m in s.pushing
        },
        marks=marks,
        baseline=baseline,
    )


def mean_curves(s: Summaries, curve: str) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per method: the map metric `curve` after each step 1..budget, mean and 95 % CI
    (stratified bootstrap); an episode that ended earlier keeps its last map."""
    out = {}
    steps = range(1, s.budget + 1)
    for m in s.methods:
        eps = [e for e in s.episodes if e.method == m]
        if eps:
            rows = _by_scene(eps, lambda e: [at_step(e, curve, k) for k in steps])
            out[m] = bootstrap_mean([np.array(g) for g in rows], s.bootstrap)
    return out
