"""`mem eval-planning`: every method on a set of test scenes -> the paper's results table.

Each (method, seed) episode writes OUT/<method>/<seed>/steps.jsonl and summary.json (as
`mem run`, without video); finished episodes are skipped, so an interrupted evaluation
resumes. Episodes run in worker processes (one env each). At the end, OUT/results.json and
OUT/results.md hold mean +- std per method of the final mIoUs, displacement, pushes,
collision rate and timings, and OUT/miou_curves.png the mIoU over the steps.
"""

from __future__ import annotations

import json
import multiprocessing as mp
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mem_maniskill.eval.belief_eval import parse_seeds
from mem_maniskill.planning.loop import METHODS, EpisodeConfig, get_method


@dataclass
class EvalPlanningConfig:
    """`mem eval-planning`: methods x test scenes, resumable, aggregated into a table."""

    methods: tuple[str, ...] = tuple(METHODS)
    seeds: str = "200000-200005"
    """Test scenes, 'A-B' inclusive or 'A,B,C'."""
    budget: int = 40
    out: Path = Path("runs/eval_planning")
    workers: int = 2
    threads: int = 1
    """Torch threads per worker."""
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)


def _episode(job: tuple[str, int, int, Path, EpisodeConfig, int]) -> tuple[str, int]:
    method, seed, budget, out, ep, threads = job
    import torch

    from mem_maniskill.eval.run import RunConfig, run

    torch.set_num_threads(threads)
    run(RunConfig(method, seed, budget, out, video=False, episode=ep))
    return method, seed


def evaluate(cfg: EvalPlanningConfig) -> dict:
    """Run the missing episodes, then aggregate all of them."""
    for m in cfg.methods:
        get_method(m)
    seeds = parse_seeds(cfg.seeds)
    if cfg.budget < 1 or cfg.workers < 1:
        raise ValueError(f"budget={cfg.budget}, workers={cfg.workers}: both must be >= 1")
    out = Path(cfg.out)
    jobs = [
        (m, s, cfg.budget, out / m / str(s), cfg.episode, cfg.threads)
        for s in seeds
        for m in cfg.methods
        if not (out / m / str(s) / "summary.json").is_file()
    ]
    if jobs:
        bar = tqdm(total=len(jobs), desc="eval-planning", unit="episode")
        if cfg.workers == 1:
            for j in jobs:
                _episode(j)
                bar.update(1)
        else:
            with mp.get_context("forkserver").Pool(cfg.workers, maxtasksperchild=4) as pool:
                for m, s in pool.imap_unordered(_episode, jobs):
                    bar.update(1)
                    bar.set_postfix(last=f"{m}/{s}")
        bar.close()
    return aggregate(out, cfg.methods, seeds)


_KEYS = ("final_occ_miou", "final_sem_miou", "displacement_m", "num_pushes")
_TIMES = ("view_selection_s", "push_selection_s", "iteration_s")


def aggregate(out: Path, methods, seeds: list[int]) -> dict:
    """results.json, results.md and miou_curves.png from the episodes' files."""
    table: dict = {}
    curves: dict = {}
    for m in methods:
        runs = [out / m / str(s) for s in seeds if (out / m / str(s) / "summary.json").is_file()]
        if not runs:
            continue
        sums = [json.loads((r / "summary.json").read_text()) for r in runs]
        row: dict = {"episodes": len(sums), "seeds": [s["seed"] for s in sums]}
        for k in _KEYS + _TIMES:
            v = [s[k] for s in sums if s[k] is not None]
            row[k] = [round(float(np.mean(v)), 4), round(float(np.std(v)), 4)] if v else None
        row["collision_pct"] = round(100 * float(np.mean([s["collision"] for s in sums])), 1)
        table[m] = row
        curves[m] = [
            [json.loads(line) for line in (r / "steps.jsonl").read_text().splitlines()]
            for r in runs
        ]
    result = {"seeds": seeds, "methods": table}
    (out / "results.json").write_text(json.dumps(result, indent=1))
    (out / "results.md").write_text(_markdown(table))
    if curves:
        _plot(curves, out / "miou_curves.png")
    return result


def _fmt(v) -> str:
    return "-" if v is None else f"{v[0]:.3f} ± {v[1]:.3f}"


def _markdown(table: dict) -> str:
    head = (
        "| Method | Occ. mIoU | Sem. mIoU | Displacement [m] | NumPush | Collisions [%] | "
        "View sel. [s] | Push sel. [s] | Iteration [s] | Episodes |\n" + "|---" * 10 + "|\n"
    )
    rows = [
        f"| {m} | {_fmt(r['final_occ_miou'])} | {_fmt(r['final_sem_miou'])} | "
        f"{_fmt(r['displacement_m'])} | {_fmt(r['num_pushes'])} | {r['collision_pct']:.1f} | "
        f"{_fmt(r['view_selection_s'])} | {_fmt(r['push_selection_s'])} | "
        f"{_fmt(r['iteration_s'])} | {r['episodes']} |"
        for m, r in table.items()
    ]
    return head + "\n".join(rows) + "\n"


def _plot(curves: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for m, runs in curves.items():
        for ax, key in zip(axes, ("occ_miou", "sem_miou")):
            n = max(len(r) for r in runs)
            # An episode that ended early keeps its last value.
            vals = np.array([[r[min(i, len(r) - 1)][key] for i in range(n)] for r in runs])
            ax.plot(np.arange(1, n + 1), vals.mean(0), label=m)
    for ax, title in zip(axes, ("Occupancy mIoU", "Semantic mIoU")):
        ax.set_xlabel("step")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
