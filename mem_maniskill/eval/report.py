"""`mem report DIR`: the paper's tables and curves from a results folder of `mem eval-planning`.

Per method, over the finished episodes of the folder's suite (OUT/suite.json): Table II's
columns (final occupancy and semantic mIoU and mAD, each mean ± std over trials of the
per-trial means over scenes, as the paper; NumPush mean ± std over episodes; the share of
episodes with a collision), Table I's timings (view selection, push selection, iteration:
mean ± std over steps), the same over the occlusion-heavy half of the scenes (hidden
fraction >= median, OUT/scenes.json), the maps after 10, 20 and 40 actions, and pushing
minus view-only methods paired per scene.
results.md puts the paper's values (tasks/benchmark/paper_values.yaml) beside ours;
results.csv and results.json hold ours; miou_curves.png the mIoUs over the steps
(mean ± std over episodes).
"""

from __future__ import annotations

import csv
import io
import json
from collections import defaultdict
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import tyro
import yaml

from mem_maniskill.envs.config import tasks_dir
from mem_maniskill.eval.suite import EpisodeKey, Suite, read_suite
from mem_maniskill.fileio import config_from_dict, write_json_atomic, write_text_atomic
from mem_maniskill.planning.loop import get_method
from mem_maniskill.planning.records import StepRecord


@dataclass
class ReportConfig:
    """`mem report DIR`: tables and curves of an eval-planning results folder."""

    out: tyro.conf.Positional[Path]
    paper: Path | None = None
    """The paper's values (default: tasks/benchmark/paper_values.yaml)."""


@dataclass(frozen=True)
class MeanStd:
    mean: float
    std: float

    @classmethod
    def of(cls, values) -> MeanStd | None:
        """Mean and (population) std of the values that are not None; None if there are none."""
        v = [float(x) for x in values if x is not None]
        return cls(round(float(np.mean(v)), 4), round(float(np.std(v)), 4)) if v else None


@dataclass
class MethodRow:
    """One method's line of the tables."""

    episodes: int
    trials: int
    seeds: list[int]
    occ_miou: MeanStd | None
    sem_miou: MeanStd | None
    sem_miou_gt: MeanStd | None
    """Semantic mIoU over the classes the scene has."""
    mad_m: MeanStd | None
    """Mean displacement of all objects per episode (m), the paper's mAD."""
    num_push: MeanStd | None
    collision_pct: float
    view_selection_s: MeanStd | None
    push_selection_s: MeanStd | None
    iteration_s: MeanStd | None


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
class Episode:
    """A finished episode's files."""

    key: EpisodeKey
    summary: dict
    steps: list[StepRecord]


def load_episodes(out: Path, suite: Suite) -> dict[str, list[Episode]]:
    """The suite's finished episodes (those with a summary.json), by method."""
    found: dict[str, list[Episode]] = defaultdict(list)
    for key in suite.episodes():
        folder = key.folder(out)
        if (folder / "summary.json").is_file():
            lines = (folder / "steps.jsonl").read_text().splitlines()
            steps = [StepRecord.from_json(json.loads(x)) for x in lines if x.strip()]
            found[key.method].append(
                Episode(key, json.loads((folder / "summary.json").read_text()), steps)
            )
    return dict(found)


def method_row(eps: list[Episode]) -> MethodRow:
    """Table II and Table I numbers of one method's episodes."""

    def over_trials(k: str) -> MeanStd | None:
        by_trial = defaultdict(list)
        for e in eps:
            if e.summary.get(k) is not None:
                by_trial[e.key.trial].append(e.summary[k])
        return MeanStd.of([np.mean(v) for v in by_trial.values()])

    def over_steps(k: str) -> MeanStd | None:
        return MeanStd.of([getattr(s, k) for e in eps for s in e.steps])

    return MethodRow(
        episodes=len(eps),
        trials=len({e.key.trial for e in eps}),
        seeds=sorted({e.key.seed for e in eps}),
        occ_miou=over_trials("final_occ_miou"),
        sem_miou=over_trials("final_sem_miou"),
        sem_miou_gt=over_trials("final_sem_miou_gt"),
        mad_m=over_trials("displacement_m"),
        num_push=MeanStd.of([e.summary["num_pushes"] for e in eps]),
        collision_pct=round(100 * float(np.mean([e.summary["collision"] for e in eps])), 1),
        view_selection_s=over_steps("view_selection_s"),
        push_selection_s=over_steps("push_selection_s"),
        iteration_s=over_steps("iteration_s"),
    )


RECOVERY_VIEWS = 3
"""A push is recovered when the map RECOVERY_VIEWS views after it is at least as good as
just before it."""


@dataclass
class PushBehaviour:
    """Whether a method wants its pushes and survives them."""

    episodes: int
    episodes_with_pushes: int
    pushes_per_episode: float
    push_preferred_pct: float | None
    """Steps with push candidates where max VIG_push beat Delta_view x VIG_nbv, VIG_nbv being
    the best fixed-set view's gain the selector compares with (% of those steps)."""
    recovery_pushes: int
    """Executed pushes followed by RECOVERY_VIEWS views within the episode."""
    recovery_occ: MeanStd | None
    """Occ. mIoU RECOVERY_VIEWS views after the push minus just before it."""
    recovery_sem: MeanStd | None
    recovered_pct: float | None
    """Pushes whose sem. mIoU RECOVERY_VIEWS views later is at least the one before (%)."""


def push_behaviour(eps: list[Episode], delta_view: float) -> PushBehaviour:
    """Pushes per episode, how often the selector preferred a push, and recovery."""
    scored = [s for e in eps for s in e.steps if s.vig_push]
    # The selector weighs the pushes against the best fixed-set view (vig_best_view).
    preferred = [
        max(s.vig_push) > delta_view * (s.vig_nbv if s.vig_best_view is None else s.vig_best_view)
        for s in scored
    ]
    occ, sem = [], []
    for e in eps:
        for i, s in enumerate(e.steps):
            after = e.steps[i + 1 : i + 1 + RECOVERY_VIEWS]
            executed = s.kind == "push" and s.events is not None and s.events.executed
            if not executed or i == 0 or len(after) < RECOVERY_VIEWS:
                continue
            if any(a.kind != "view" for a in after) or after[-1].sem_miou is None:
                continue
            before = e.steps[i - 1]
            occ.append(after[-1].occ_miou - before.occ_miou)
            sem.append(after[-1].sem_miou - before.sem_miou)
    pushes = [e.summary["num_pushes"] for e in eps]
    return PushBehaviour(
        episodes=len(eps),
        episodes_with_pushes=sum(n > 0 for n in pushes),
        pushes_per_episode=round(float(np.mean(pushes)), 3) if eps else 0.0,
        push_preferred_pct=round(100 * float(np.mean(preferred)), 1) if preferred else None,
        recovery_pushes=len(sem),
        recovery_occ=MeanStd.of(occ),
        recovery_sem=MeanStd.of(sem),
        recovered_pct=round(100 * float(np.mean([d >= 0 for d in sem])), 1) if sem else None,
    )


_SCENE_KEYS = ("final_occ_miou", "final_sem_miou", "displacement_m", "num_pushes", "collision")


CHECKPOINT_STEPS = (10, 20, 40)
"""The steps at which `at_steps` reads the maps (the budget is added when it is not one)."""


@dataclass
class AtStep:
    """One method's maps after a given number of actions, mean ± std over episodes."""

    step: int
    episodes: int
    occ_miou: MeanStd | None
    sem_miou: MeanStd | None


def at_steps(eps: list[Episode], budget: int) -> list[AtStep]:
    """The map after 10, 20, 40 actions (and the budget), up to the budget. An episode that
    ended earlier (map complete, or a collision) counts with its last map."""
    marks = sorted({s for s in CHECKPOINT_STEPS if s <= budget} | {budget})
    rows = []
    for mark in marks:
        last = [next((r for r in reversed(e.steps) if r.step <= mark), None) for e in eps]
        last = [r for r in last if r is not None]
        rows.append(
            AtStep(
                mark,
                len(last),
                MeanStd.of([r.occ_miou for r in last]),
                MeanStd.of([r.sem_miou for r in last]),
            )
        )
    return rows


def per_scene(eps: list[Episode]) -> dict[str, dict[str, float]]:
    """The final numbers of each scene, averaged over its finished trials."""
    by_seed = defaultdict(list)
    for e in eps:
        by_seed[str(e.key.seed)].append(e.summary)
    return {
        seed: {k: round(float(np.mean([x[k] for x in sums])), 5) for k in _SCENE_KEYS}
        for seed, sums in by_seed.items()
    }


def report(out: Path, paper: Path | None = None) -> dict:
    """results.json, results.md, results.csv and miou_curves.png of results folder `out`."""
    out = Path(out)
    suite = read_suite(out)
    occlusion = _occlusion(out, suite.seeds)
    heavy = [s for s in suite.seeds if occlusion[s] >= float(np.median(list(occlusion.values())))]
    episodes = load_episodes(out, suite)
    methods = [m for m in suite.methods if m in episodes]
    table = {m: method_row(episodes[m]) for m in methods}
    heavy_eps = {m: [e for e in episodes[m] if e.key.seed in heavy] for m in methods}
    heavy_table = {m: method_row(v) for m, v in heavy_eps.items() if v}
    scenes = {m: per_scene(episodes[m]) for m in methods}
    paired = {
        "all": paired_differences(scenes, methods, suite.seeds),
        "occlusion_heavy": paired_differences(scenes, methods, heavy),
    }
    pushing = {
        m: push_behaviour(episodes[m], suite.episode.selector.delta_view)
        for m in methods
        if get_method(m).pushes != "none"
    }
    steps = {m: at_steps(episodes[m], suite.budget) for m in methods}
    done = sum(len(v) for v in episodes.values())
    result = {
        "suite": suite.name,
        "seeds": suite.seeds,
        "trials": suite.trials,
        "budget": suite.budget,
        "episodes": {"finished": done, "total": len(suite.episodes())},
        "hidden_fraction": {str(k): v for k, v in occlusion.items()},
        "occlusion_heavy_seeds": heavy,
        "methods": {m: asdict(r) for m, r in table.items()},
        "occlusion_heavy": {m: asdict(r) for m, r in heavy_table.items()},
        "per_scene": scenes,
        "paired": paired,
        "pushing": {m: asdict(r) for m, r in pushing.items()},
        "at_steps": {m: [asdict(r) for r in rows] for m, rows in steps.items()},
    }
    write_json_atomic(out / "results.json", result)
    write_text_atomic(
        out / "results.md", _markdown(result, table, heavy_table, steps, paper_values(paper))
    )
    write_text_atomic(out / "results.csv", _csv({"all": table, "occlusion_heavy": heavy_table}))
    if episodes:
        _plot({m: [e.steps for e in episodes[m]] for m in methods}, out / "miou_curves.png")
    return result


def _occlusion(out: Path, seeds: list[int]) -> dict[int, float]:
    path = out / "scenes.json"
    cache = json.loads(path.read_text()) if path.is_file() else {}
    missing = [s for s in seeds if str(s) not in cache]
    if missing:
        raise ValueError(
            f"{path}: no hidden fraction of scenes {missing}; run eval-planning on {out}"
        )
    return {s: cache[str(s)] for s in seeds}


def paired_differences(per_scene: dict, methods, seeds: list[int]) -> dict[str, dict]:
    """Each pushing method against each view-only one on the scenes both finished: the
    per-scene difference of the final mIoUs (mean, std) and on how many scenes it is above /
    below zero (an episode without pushes repeats the view-only one's views, so ties are
    exact). Scenes differ more from each other than methods do: the sharper comparison."""
    pushing = [m for m in methods if m in per_scene and get_method(m).pushes != "none"]
    viewing = [m for m in methods if m in per_scene and get_method(m).pushes == "none"]
    pairs = {}
    for p in pushing:
        for v in viewing:
            common = [str(s) for s in seeds if str(s) in per_scene[p] and str(s) in per_scene[v]]
            if not common:
                continue
            row: dict = {"scenes": len(common)}
            for key in ("final_occ_miou", "final_sem_miou"):
                d = np.array([per_scene[p][s][key] - per_scene[v][s][key] for s in common])
                row[key] = {
                    "diff": [round(float(d.mean()), 4), round(float(d.std()), 4)],
                    "better": int((d > 0).sum()),
                    "worse": int((d < 0).sum()),
                }
            pairs[f"{p} - {v}"] = row
    return pairs


def _fmt(v: MeanStd | list[float] | None, digits: int = 3) -> str:
    if v is None:
        return "-"
    mean, std = (v.mean, v.std) if isinstance(v, MeanStd) else v
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"


_QUALITY = (
    ("Occ. mIoU", "occ_miou", _fmt),
    ("Sem. mIoU", "sem_miou", _fmt),
    ("mAD [m]", "mad_m", _fmt),
    ("NumPush", "num_push", lambda v: _fmt(v, 2)),
    ("Collisions [%]", "collision_pct", _pct),
)
_TIMING = (
    ("View selection [s]", "view_selection_s", _fmt),
    ("Push selection [s]", "push_selection_s", _fmt),
    ("Iteration [s]", "iteration_s", _fmt),
)


def _table(
    table: dict[str, MethodRow], columns, paper: dict[str, PaperRow] | None, extra=()
) -> str:
    """A markdown table: the columns for each method, each followed by the paper's value
    (when `paper` is given), then the `extra` columns."""
    head = ["Method"]
    for name, _, _ in columns:
        head += [name, "paper"] if paper is not None else [name]
    head += [name for name, _, _ in extra] + ["Episodes"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for m, row in table.items():
        cells = [m]
        for _, key, fmt in columns:
            cells.append(fmt(getattr(row, key)))
            if paper is not None:
                ref = paper.get(m)
                cells.append(fmt(getattr(ref, key)) if ref is not None else "-")
        cells += [fmt(getattr(row, key)) for _, key, fmt in extra]
        cells.append(str(row.episodes))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _markdown(
    result: dict, table, heavy_table, steps: dict[str, list[AtStep]], paper: dict[str, PaperRow]
) -> str:
    n = result["episodes"]
    md = [
        f"Suite {result['suite']}: {len(result['seeds'])} scenes x {result['trials']} trials x "
        f"budget {result['budget']}; {n['finished']} of {n['total']} episodes finished.\n",
        "Map quality at the end of the episode (Table II). mIoUs and mAD: mean ± std over "
        "trials of the per-trial means; NumPush: mean ± std over episodes; Collisions: "
        "episodes with a fall or tip. `paper`: the paper's value (25 scenes x 3 trials x 40 "
        "actions).\n",
        _table(table, _QUALITY, paper, extra=(("Sem. mIoU (GT classes)", "sem_miou_gt", _fmt),)),
        "Timings per step (Table I): mean ± std over all steps.\n",
        _table(table, _TIMING, paper),
    ]
    if heavy_table:
        md += [
            f"Occlusion-heavy scenes {result['occlusion_heavy_seeds']} (hidden fraction >= "
            "median):\n",
            _table(heavy_table, _QUALITY, None),
        ]
    if steps:
        md += [_at_steps_markdown(steps)]
    if result["paired"]["all"]:
        md += [_paired_markdown(result["paired"])]
    if result["pushing"]:
        md += [_pushing_markdown(result["pushing"])]
    return "\n".join(md)


def _at_steps_markdown(steps: dict[str, list[AtStep]]) -> str:
    marks = [r.step for r in next(iter(steps.values()))]
    lines = [
        "Map quality after a number of actions: occ. / sem. mIoU, mean ± std over episodes "
        "(an episode that ended earlier counts with its last map):\n",
        "| Method | " + " | ".join(f"Step {k}" for k in marks) + " |",
        "|---" * (len(marks) + 1) + "|",
    ]
    for m, rows in steps.items():
        cells = [f"{_fmt(r.occ_miou)} / {_fmt(r.sem_miou)}" for r in rows]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _pushing_markdown(pushing: dict) -> str:
    lines = [
        f"Pushing: episodes with pushes, pushes per episode, steps where the selector preferred "
        f"a push (VIG_push > Delta_view x VIG_nbv), and recovery ({RECOVERY_VIEWS} views after "
        "an executed push minus just before it; pushes recovered in sem. mIoU):\n",
        "| Method | Episodes with pushes | Pushes / episode | Push preferred | Pushes scored | "
        "Recovery occ. | Recovery sem. | Recovered |",
        "|---" * 8 + "|",
    ]
    for m, r in pushing.items():
        occ, sem = (MeanStd(**v) if v else None for v in (r["recovery_occ"], r["recovery_sem"]))
        lines.append(
            f"| {m} | {r['episodes_with_pushes']}/{r['episodes']} | {r['pushes_per_episode']} | "
            f"{_pct(r['push_preferred_pct'])} | {r['recovery_pushes']} | {_fmt(occ)} | "
            f"{_fmt(sem)} | {_pct(r['recovered_pct'])} |"
        )
    return "\n".join(lines) + "\n"


def _csv(tables: dict[str, dict[str, MethodRow]]) -> str:
    """One line per (scenes, method): episodes, trials, then mean and std of each number."""
    stats = [f.name for f in fields(MethodRow) if f.name not in ("episodes", "trials", "seeds")]
    head = ["scenes", "method", "episodes", "trials"]
    for k in stats:
        head += [k] if k == "collision_pct" else [f"{k}_mean", f"{k}_std"]
    rows = [head]
    for part, table in tables.items():
        for m, r in table.items():
            line = [part, m, r.episodes, r.trials]
            for k in stats:
                v = getattr(r, k)
                if k == "collision_pct":
                    line.append(v)
                else:
                    line += ["", ""] if v is None else [v.mean, v.std]
            rows.append(line)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def _paired_markdown(paired: dict) -> str:
    lines = [
        "Paired per scene, pushing minus view-only: mean ± std of the difference "
        "(scenes higher / lower / all):\n",
        "| Pair | Occ. mIoU, all | Sem. mIoU, all | Occ. mIoU, occlusion-heavy | "
        "Sem. mIoU, occlusion-heavy |",
        "|---" * 5 + "|",
    ]
    for name in paired["all"]:
        cells = []
        for part in ("all", "occlusion_heavy"):
            r = paired[part].get(name)
            for key in ("final_occ_miou", "final_sem_miou"):
                if r is None:
                    cells.append("-")
                else:
                    d = r[key]["diff"]
                    n = f"{r[key]['better']}/{r[key]['worse']}/{r['scenes']}"
                    cells.append(f"{d[0]:+.3f} ± {d[1]:.3f} ({n})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _plot(curves: dict[str, list[list[StepRecord]]], path: Path) -> None:
    """The mIoUs over the steps per method: mean over episodes, shaded ± std."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for m, runs in curves.items():
        runs = [r for r in runs if r]
        if not runs:
            continue
        n = max(len(r) for r in runs)
        for ax, key in zip(axes, ("occ_miou", "sem_miou")):
            # An episode that ended early keeps its last value.
            vals = np.array([[getattr(r[min(i, len(r) - 1)], key) for i in range(n)] for r in runs])
            x, mean, std = np.arange(1, n + 1), vals.mean(0), vals.std(0)
            (line,) = ax.plot(x, mean, label=f"{m} ({len(runs)})")
            ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.15)
    for ax, title in zip(axes, ("Occupancy mIoU", "Semantic mIoU")):
        ax.set_xlabel("step")
        ax.set_title(f"{title} (mean ± std over episodes)")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
