"""A results page from a benchmark's summaries: the markdown tables and the mIoU curves PNG.

Everything here is a function of `Summaries`, `Tables` and the paper's values: the same
summaries give the same page, byte for byte.
"""

from __future__ import annotations

from pathlib import Path

from mem_maniskill.eval.aggregate import (
    RECOVERY_VIEWS,
    Estimate,
    PaperRow,
    Provenance,
    Summaries,
    Tables,
    is_analysis,
    mean_curves,
)
from mem_maniskill.planning.loop import get_method

FIGURE = "miou_curves.png"
"""The page's figure, in the folder NAME/ beside NAME.md."""


def _ci(e: Estimate | None, digits: int = 3, sign: bool = False) -> str:
    """'mean [low, high]' (`sign`: with + on positive numbers)."""
    if e is None:
        return "-"
    f = f"{{:{'+' if sign else ''}.{digits}f}}"
    return f"{f.format(e.mean)} [{f.format(e.low)}, {f.format(e.high)}]"


def _paper(v: list[float] | float | None, digits: int = 3) -> str:
    """A paper value: 'mean ± std' or a number; '-' where the paper has none."""
    if v is None:
        return "-"
    if isinstance(v, list):
        return f"{v[0]:.{digits}f} ± {v[1]:.{digits}f}"
    return f"{v:.{digits}f}"


def _seconds(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def _label(method: str) -> str:
    return f"{method} †" if is_analysis(method) else method


def _table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows]) + "\n"


def provenance_line(p: Provenance | None) -> str:
    """What ran: commit, command, machine and the weights' sha256, or that it was not recorded."""
    if p is None:
        return "Run: provenance not recorded (the results folder had no provenance.json).\n"
    commit = (
        "commit not recorded (not a git checkout)" if p.commit is None else f"commit `{p.commit}`"
    )
    dirty = ", with uncommitted changes" if p.dirty else ""
    resumed = ""
    if p.resumed:
        other = {r.get("commit") for r in p.resumed if isinstance(r, dict)} - {None, p.commit}
        at = ", ".join(f"`{c}`" for c in sorted(other))
        resumed = f"; resumed {len(p.resumed)} time(s)" + (f", at commit(s) {at}" if at else "")
    weights = ", ".join(f"`{f}` {sha}" for f, sha in p.weights.items()) or "none recorded"
    return (
        f"Run: {commit}{dirty}; `{p.command}`; on {p.machine}, Python {p.python}, "
        f"torch {p.torch}{resumed}.\nWeights (sha256): {weights}.\n"
    )


def _main_table(t: Tables, paper: dict[str, PaperRow]) -> str:
    head = ["Method", "Occ. mIoU", "paper", "Sem. mIoU", "paper", "Pushes / episode", "paper"]
    head += ["mAD [m]", "paper", "Collisions [%]", "paper", "Episodes"]
    rows = []
    for m, r in t.methods.items():
        ref = paper.get(m, PaperRow())
        rows.append(
            [_label(m), _ci(r.occ_miou), _paper(ref.occ_miou), _ci(r.sem_miou)]
            + [_paper(ref.sem_miou), _ci(r.num_pushes, 2), _paper(ref.num_push, 2)]
            + [_ci(r.mad_m), _paper(ref.mad_m), _ci(r.collision_pct, 1)]
            + [_paper(ref.collision_pct, 1), str(r.episodes)]
        )
    return _table(head, rows)


def _at_steps_table(t: Tables) -> str:
    head = ["Method"] + [f"{name} @{k}" for k in t.marks for name in ("Occ.", "Sem.")]
    rows = [
        [_label(m)] + [_ci(e) for a in r.at_steps for e in (a.occ_miou, a.sem_miou)]
        for m, r in t.methods.items()
    ]
    return _table(head, rows)


def _paired_table(t: Tables) -> str:
    head = ["Method", "Occ. mIoU diff", "higher / lower", "Sem. mIoU diff", "higher / lower"]
    rows = [
        [_label(m)]
        + [
            cell
            for p in (r.occ_miou, r.sem_miou)
            for cell in (_ci(p.diff, sign=True), f"{p.higher} / {p.lower} of {r.scenes}")
        ]
        for m, r in t.paired.items()
    ]
    return _table(head, rows)


def _push_table(t: Tables) -> str:
    head = ["Method", "Pushes / episode", "Immediate sem. change"]
    head += [f"Recovery sem. ({RECOVERY_VIEWS} views)", "Final sem. gain vs view-only"]

    def counted(e: Estimate | None) -> str:
        return "-" if e is None else f"{_ci(e, sign=True)}, {e.n} pushes"

    rows = [
        [_label(m), _ci(r.pushes_per_episode, 2), counted(r.immediate_sem)]
        + [counted(r.recovery_sem), _ci(r.final_gain_sem, sign=True)]
        for m, r in t.pushing.items()
    ]
    return _table(head, rows)


def _timing_table(t: Tables, paper: dict[str, PaperRow]) -> str:
    head = ["Method", "View selection [s]", "paper", "Push selection [s]", "paper"]
    head += ["Iteration [s]", "paper"]
    rows = []
    for m, r in t.methods.items():
        ref = paper.get(m, PaperRow())
        rows.append(
            [_label(m), _seconds(r.view_selection_s), _paper(ref.view_selection_s)]
            + [_seconds(r.push_selection_s), _paper(ref.push_selection_s)]
            + [_seconds(r.iteration_s), _paper(ref.iteration_s)]
        )
    return _table(head, rows)


def _one_trial(s: Summaries) -> str:
    """The note on the methods that ran one trial (no random choices), if the suite has any."""
    single = [m for m in s.methods if not get_method(m).seeded]
    if s.trials == 1 or not single:
        return ""
    return f" ({', '.join(single)}: one trial, its episodes make no random choices)"


def markdown(s: Summaries, t: Tables, paper: dict[str, PaperRow]) -> str:
    """The results page NAME.md of summaries `s` (tables `t`), the paper's values beside."""
    b = s.bootstrap
    md = [
        f"# Results: {s.name}\n",
        f"Suite `{s.suite}`: {len(s.seeds)} scenes x {s.trials} trials x {s.budget} actions"
        f"{_one_trial(s)}; {len(s.episodes)} of {s.total} episodes finished. Written by "
        "`mem report`; "
        f"`mem report --summaries docs/results/{s.name}.json` rewrites it from its summaries "
        f"({s.name}.json).\n",
        provenance_line(s.provenance),
        "## Map quality at the end of the episode\n",
        "Mean over scenes x trials [95 % CI: stratified bootstrap, scenes resampled and then "
        f"trials within each, {b.resamples} resamples, seed {b.seed}]. `paper`: the paper's "
        "Table II, mean ± std over 3 trials of 25 scenes x 40 actions.\n",
        _main_table(t, paper),
    ]
    if t.marks:
        md += ["Map quality after k actions (an episode that ended earlier: its last map):\n"]
        md += [_at_steps_table(t)]
    md += [f"## Against view-only ({t.baseline}), paired by scene\n"]
    if t.paired:
        md += [
            f"Per scene the method's mean over its trials minus {t.baseline}'s, then the mean "
            "over scenes [95 % bootstrap CI over scenes]; higher / lower: scenes where the "
            "method's final map is better / worse.\n",
            _paired_table(t),
        ]
    else:
        md += [f"No scene has episodes of both {t.baseline} and another method.\n"]
    if t.pushing:
        md += [
            "## Where the pushing gain goes\n",
            "Immediate: sem. mIoU after the push step minus after the step before it. "
            f"Recovery: {RECOVERY_VIEWS} views after the push minus before it (pushes followed "
            f"by {RECOVERY_VIEWS} views). Both over the executed pushes [95 % CI: scenes "
            "resampled, then pushes within]. Final gain: the paired sem. difference above.\n",
            _push_table(t),
        ]
    md += [
        "## Timings\n",
        "Seconds per step: mean over episodes of each episode's mean (push selection: over the "
        "steps that selected a push). `paper`: Table I.\n",
        _timing_table(t, paper),
        f"![Occupancy and semantic mIoU over the steps, mean and 95 % CI]({s.name}/{FIGURE})\n",
    ]
    if any(is_analysis(m) for m in t.methods):
        md += [
            "† An analysis mode: it uses what a robot does not have (ground truth in its "
            "training reward or the simulator's true motions), a bound rather than a method.\n"
        ]
    return "\n".join(md)


def plot_curves(s: Summaries, path: Path) -> None:
    """Occupancy and semantic mIoU over the steps per method: mean and 95 % CI per step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, curve, title in zip(
        axes, ("occ_miou", "sem_miou"), ("Occupancy mIoU", "Semantic mIoU")
    ):
        for m, (mean, low, high) in mean_curves(s, curve).items():
            x = np.arange(1, len(mean) + 1)
            (line,) = ax.plot(x, mean, label=_label(m))
            ax.fill_between(x, low, high, color=line.get_color(), alpha=0.15)
        ax.set_xlabel("step")
        ax.set_title(f"{title} (mean, 95 % CI)")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
