"""`mem eval-planning`: every method on a set of test scenes -> the paper's results table.

Each (method, seed) episode writes OUT/<method>/<seed>/steps.jsonl and summary.json (as
`mem run`, without video); finished episodes are skipped, so an interrupted evaluation
resumes. Episodes run in worker processes (one env each). At the end, OUT/results.json and
OUT/results.md hold mean +- std per method of the final mIoUs, displacement, pushes,
collision rate and timings, over all scenes and over the occlusion-heavy half (by the
fraction of object cells no fixed view can see, OUT/scenes.json), and OUT/miou_curves.png
the mIoU over the steps.
"""

from __future__ import annotations

import json
import multiprocessing as mp
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from mem_maniskill.envs.config import WristCamera
from mem_maniskill.envs.motion import look_at_pose
from mem_maniskill.envs.shelf_env import make_shelf_env
from mem_maniskill.eval.belief_eval import parse_seeds
from mem_maniskill.fileio import write_json_atomic
from mem_maniskill.mapping.ground_truth import Primitives, ground_truth
from mem_maniskill.planning.loop import METHODS, EpisodeConfig, get_method
from mem_maniskill.planning.views import fixed_views
from mem_maniskill.planning.vig import VIGConfig, visibility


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
    suite: Path | None = None
    """YAML suite (e.g. tasks/planning_eval.yaml) whose keys methods / seeds / budget
    replace those fields."""
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)

    def apply_suite(self) -> None:
        if self.suite is None:
            return
        import yaml

        data = yaml.safe_load(Path(self.suite).read_text()) or {}
        unknown = set(data) - {"methods", "seeds", "budget"}
        if unknown:
            raise ValueError(
                f"{self.suite}: unknown keys {sorted(unknown)}; allowed methods, seeds, budget"
            )
        defaults = EvalPlanningConfig()
        for key in ("methods", "seeds", "budget"):
            if key in data and getattr(self, key) != getattr(defaults, key):
                raise ValueError(
                    f"{key}: given both as a flag and in the suite {self.suite}; use one"
                )
        if "methods" in data:
            self.methods = tuple(data["methods"])
        if "seeds" in data:
            self.seeds = str(data["seeds"])
        if "budget" in data:
            self.budget = int(data["budget"])


def _episode(job: tuple[str, int, int, Path, EpisodeConfig, int]) -> tuple[str, int]:
    method, seed, budget, out, ep, threads = job
    import torch

    from mem_maniskill.eval.run import RunConfig, run

    torch.set_num_threads(threads)
    run(RunConfig(method, seed, budget, out, video=False, episode=ep))
    return method, seed


def evaluate(cfg: EvalPlanningConfig) -> dict:
    """Run the missing episodes, then aggregate all of them."""
    cfg.apply_suite()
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
    return aggregate(out, cfg.methods, seeds, cfg.episode)


def hidden_cells(u, grid, cfg: VIGConfig | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(true semantics [X, Y], hidden [X, Y] bool): object cells of which no fixed-set view
    sees any voxel, ray-cast through the true occupancy (every 4th pixel)."""
    return hidden_cells_of(Primitives(**u.object_primitives()), u.task_config.shelf, grid, cfg)


def hidden_cells_of(
    prims: Primitives, shelf, grid, cfg: VIGConfig | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """`hidden_cells` of the given object parts (e.g. a scene with one object taken out)."""
    gt = ground_truth(prims, grid)
    cfg = cfg or VIGConfig(camera=WristCamera(width=320, height=240), stride=4)
    poses = look_at_pose(*fixed_views(shelf))
    vis = visibility(gt.occupancy.float(), poses, grid, cfg).amax(dim=0)
    seen = ((vis > 0.5) & gt.occupancy).any(dim=-1)
    return gt.semantics, (gt.semantics > 0) & ~seen


def hidden_share(semantics: torch.Tensor, hidden: torch.Tensor) -> float:
    """The fraction of top-down object cells that are hidden (`hidden_cells`' outputs)."""
    return float(hidden.sum() / (semantics > 0).sum().clamp(min=1))


def hidden_fraction(u, grid, cfg: VIGConfig | None = None) -> float:
    """Occlusion of the current scene: `hidden_share` of its `hidden_cells`."""
    return hidden_share(*hidden_cells(u, grid, cfg))


def scene_occlusion(out: Path, seeds: list[int], episode: EpisodeConfig) -> dict[int, float]:
    """`hidden_fraction` of each scene at reset, cached in OUT/scenes.json."""
    path = out / "scenes.json"
    cache = {int(k): v for k, v in json.loads(path.read_text()).items()} if path.is_file() else {}
    missing = [s for s in seeds if s not in cache]
    if missing:
        from mem_maniskill.cnabu.inference import load_observation_updater

        grid = load_observation_updater(episode.obs_weights).grid
        env = make_shelf_env(obs_mode="none")
        for s in missing:
            env.reset(seed=s)
            cache[s] = round(hidden_fraction(env.unwrapped, grid), 4)
        env.close()
        write_json_atomic(path, {str(k): v for k, v in sorted(cache.items())})
    return {s: cache[s] for s in seeds}


_KEYS = ("final_occ_miou", "final_sem_miou", "final_sem_miou_gt", "displacement_m", "num_pushes")
_TIMES = ("view_selection_s", "push_selection_s", "iteration_s")


def aggregate(out: Path, methods, seeds: list[int], episode: EpisodeConfig | None = None) -> dict:
    """results.json, results.md and miou_curves.png from the episodes' files. Scenes whose
    hidden fraction is at least the median are the occlusion-heavy ones (second table)."""
    occlusion = scene_occlusion(out, seeds, episode or EpisodeConfig())
    heavy = [s for s in seeds if occlusion[s] >= float(np.median(list(occlusion.values())))]
    table: dict = {}
    heavy_table: dict = {}
    curves: dict = {}
    per_scene: dict = {}  # the final numbers of every finished episode, by method and seed
    for m in methods:
        runs = [out / m / str(s) for s in seeds if (out / m / str(s) / "summary.json").is_file()]
        if not runs:
            continue
        sums = [json.loads((r / "summary.json").read_text()) for r in runs]
        table[m] = _row(sums)
        per_scene[m] = {str(x["seed"]): {k: x[k] for k in _SCENE_KEYS} for x in sums}
        hs = [x for x in sums if x["seed"] in heavy]
        if hs:
            heavy_table[m] = _row(hs)
        curves[m] = [
            [json.loads(line) for line in (r / "steps.jsonl").read_text().splitlines()]
            for r in runs
        ]
    paired = {
        "all": paired_differences(per_scene, methods, seeds),
        "occlusion_heavy": paired_differences(per_scene, methods, heavy),
    }
    result = {
        "seeds": seeds,
        "hidden_fraction": {str(k): v for k, v in occlusion.items()},
        "occlusion_heavy_seeds": heavy,
        "methods": table,
        "occlusion_heavy": heavy_table,
        "per_scene": per_scene,
        "paired": paired,
    }
    write_json_atomic(out / "results.json", result)
    md = _markdown(table)
    if heavy_table:
        md += f"\nOcclusion-heavy scenes {heavy} (hidden fraction >= median):\n\n"
        md += _markdown(heavy_table)
    if paired["all"]:
        md += "\n" + _paired_markdown(paired)
    (out / "results.md").write_text(md)
    if curves:
        _plot(curves, out / "miou_curves.png")
    return result


def _row(sums: list[dict]) -> dict:
    row: dict = {"episodes": len(sums), "seeds": [s["seed"] for s in sums]}
    for k in _KEYS + _TIMES:
        v = [s[k] for s in sums if s.get(k) is not None]  # sem_miou_gt: newer summaries
        row[k] = [round(float(np.mean(v)), 4), round(float(np.std(v)), 4)] if v else None
    row["collision_pct"] = round(100 * float(np.mean([s["collision"] for s in sums])), 1)
    return row


_SCENE_KEYS = ("final_occ_miou", "final_sem_miou", "displacement_m", "num_pushes", "collision")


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


def _fmt(v) -> str:
    return "-" if v is None else f"{v[0]:.3f} ± {v[1]:.3f}"


def _markdown(table: dict) -> str:
    head = (
        "| Method | Occ. mIoU | Sem. mIoU | Sem. mIoU (GT classes) | Displacement [m] | NumPush | "
        "Collisions [%] | View sel. [s] | Push sel. [s] | Iteration [s] | Episodes |\n"
        + "|---" * 11
        + "|\n"
    )
    rows = [
        f"| {m} | {_fmt(r['final_occ_miou'])} | {_fmt(r['final_sem_miou'])} | "
        f"{_fmt(r['final_sem_miou_gt'])} | {_fmt(r['displacement_m'])} | "
        f"{_fmt(r['num_pushes'])} | {r['collision_pct']:.1f} | "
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
