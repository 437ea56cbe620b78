"""`mem`: the command-line entry point, one subcommand per job (tyro)."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import tyro
import yaml

from mem_maniskill.cnabu.generate import GenerateConfig
from mem_maniskill.cnabu.train import TrainConfig
from mem_maniskill.envs.config import ShelfTaskConfig
from mem_maniskill.eval.belief_eval import EvalBeliefConfig
from mem_maniskill.eval.demo import DemoConfig
from mem_maniskill.eval.planning_eval import EvalPlanningConfig
from mem_maniskill.eval.push_eval import EvalPushConfig
from mem_maniskill.eval.report import ReportConfig
from mem_maniskill.eval.reveal_eval import EvalRevealConfig
from mem_maniskill.eval.run import RunConfig
from mem_maniskill.eval.sequences import RecordSequencesConfig
from mem_maniskill.eval.veto_eval import EvalVetoConfig
from mem_maniskill.parallel import end_workers_on_sigterm
from mem_maniskill.rl.train import TrainNBVConfig


@dataclass
class SceneConfig:
    """`mem scene`: build one scene and print its objects and its hardness."""

    seed: int = 3
    """Scene seed."""
    task: Path | None = None
    """Task spec YAML (default: the shipped tasks/shelf.yaml)."""
    json: bool = False
    """Print JSON instead of a table."""


@dataclass
class ScenesHardConfig:
    """`mem scenes-hard`: the first N seeds of a split whose scenes pass the hardness filter
    (at least `scene.min_hidden_objects` objects no fixed view sees)."""

    split: Literal["train", "val", "test"] = "test"
    n: int = 25
    json: bool = False
    """Print JSON (seeds and every scanned scene's record) instead of the seed list."""
    task: Path | None = None
    """Task spec YAML (default: tasks/shelf.yaml)."""
    cache: Path | None = None
    """JSON of per-scene records, written after each scene: a rerun resumes from it."""


@dataclass
class BenchConfig:
    """`mem bench fusion|env|vig|plan|nbv-env|sac`: timings compared against a reference in
    the same run."""

    what: tyro.conf.Positional[Literal["fusion", "env", "vig", "plan", "nbv-env", "sac"]]
    """fusion: ours vs Open3D VoxelBlockGrid on the same frames; env: reset and camera moves
    (planner vs the reference planner); vig: batched VIG of the 300 fixed views vs a per-ray
    reference; plan: view-selection, push-selection and iteration seconds of every method on
    one scene, push selection also against its per-candidate reference; nbv-env:
    MEM-ShelfNBV-v1 steps/s with 1 and 2 processes (scaling); sac: the NBV agent's SAC update
    (stages) against Stable-Baselines3's on the same replay buffer."""
    frames: int = 10
    """Frames (fusion) or camera moves and push plans (env) to time; vig: reference views =
    frames // 5; nbv-env: steps per process; sac: updates per variant."""
    stride: int = 16
    """vig: pixel stride of the cast rays."""
    seed: int = 3
    budget: int = 8
    """plan: steps per method."""
    methods: tuple[str, ...] = ()
    """plan: only these methods (default: all); each pushing one also runs with the
    per-candidate reference push selection."""
    policy: Path | None = None
    """nbv-env: also time view selection by this trained policy (a SAC .zip); plan: the
    policy file of the RL methods (default: the shipped ones, skipped when missing)."""
    device: str = "cpu"
    threads: int | None = None
    """sac: torch threads (default: torch's own choice)."""


def scene(cfg: SceneConfig) -> list[dict]:
    """Build the scene of `cfg.seed` (settled) and print each object and its hardness."""
    from mem_maniskill.envs.shelf_env import make_shelf_env
    from mem_maniskill.eval.hardness import scene_hardness

    if cfg.seed < 0:
        raise ValueError(f"seed={cfg.seed}: must be >= 0")
    task = ShelfTaskConfig.from_yaml(cfg.task) if cfg.task is not None else None
    env = make_shelf_env(obs_mode="none", task_config=task)
    hardness = scene_hardness(env, cfg.seed)
    objects = env.unwrapped.scene_objects()
    env.close()
    if cfg.json:
        print(json.dumps(asdict(hardness) | {"objects": objects}, indent=1))
    else:
        print(
            f"seed {cfg.seed}: {len(objects)} objects, {hardness.hidden_objects} hidden from "
            f"every fixed view, hidden fraction {hardness.hidden_fraction:.3f}, "
            f"{'hard' if hardness.hard else 'not hard'}"
        )
        for o in objects:
            p = o["position"]
            print(
                f"  {o['class_name']:16s} id {o['class_id']:2d}  x {p[0]:+.3f} y {p[1]:.3f} "
                f"z {p[2]:.3f}  yaw {math.degrees(o['yaw']):+7.1f} deg  size {o['size']}"
            )
    return objects


def scenes_hard(cfg: ScenesHardConfig) -> list[int]:
    """Print the first `cfg.n` hard seeds of `cfg.split`."""
    from mem_maniskill.eval.hardness import scan_hardness

    records = scan_hardness(cfg.split, cfg.n, cfg.task, cfg.cache)
    seeds = [r.seed for r in records if r.hard]
    if cfg.json:
        scanned = {"scanned": len(records), "scenes": [asdict(r) for r in records]}
        print(json.dumps({"split": cfg.split, "seeds": seeds} | scanned, indent=1))
    else:
        print(",".join(map(str, seeds)))
    return seeds


def demo(cfg: DemoConfig) -> None:
    from mem_maniskill.eval.demo import run_demo

    steps = run_demo(cfg)
    last = steps[-1]
    print(
        json.dumps(
            {
                "out": str(cfg.out),
                "steps": len(steps),
                "occ_miou": last["occ_miou"],
                "sem_miou": last["sem_miou"],
            }
        )
    )


def bench(cfg: BenchConfig) -> None:
    from mem_maniskill.eval import bench as b
    from mem_maniskill.eval.bench_sac import bench_sac

    jobs = {
        "fusion": b.bench_fusion,
        "env": b.bench_env,
        "vig": b.bench_vig,
        "plan": b.bench_plan,
        "nbv-env": b.bench_nbv_env,
        "sac": lambda c: bench_sac(c.frames, c.device, c.threads, c.seed),
    }
    result = jobs[cfg.what](cfg)
    print(json.dumps(result, indent=1))


def _print_dataset(out: Path, manifest: dict) -> None:
    print(json.dumps({"out": str(out), **manifest["counts"], "complete": manifest["complete"]}))


def generate(cfg: GenerateConfig) -> None:
    from mem_maniskill.cnabu.generate import generate as run

    _print_dataset(cfg.out, run(cfg))


def record_sequences(cfg: RecordSequencesConfig) -> None:
    from mem_maniskill.eval.sequences import record_sequences as run

    _print_dataset(cfg.out, run(cfg))


def train_cnabu(cfg: TrainConfig) -> None:
    from mem_maniskill.cnabu.train import train

    result = train(cfg)
    print(
        json.dumps({"out": result["out"], "best_val": result["best_val"], **result["history"][-1]})
    )


def train_nbv(cfg: TrainNBVConfig) -> None:
    from mem_maniskill.rl.train import train

    result = train(cfg)
    last = result["eval"][-1] if result["eval"] else {}
    print(json.dumps({"out": result["out"], "steps": result["steps"], **last}))


def eval_belief(cfg: EvalBeliefConfig) -> None:
    from mem_maniskill.eval.belief_eval import eval_belief as run

    result = run(cfg)
    if cfg.json:
        print(json.dumps(result, indent=1))
    else:
        print(f"seeds {result['seeds']}, {result['views']} views, grid {result['grid']}")
        for name in cfg.updater:
            r = result[name]
            print(
                f"  {name:10s} occ mIoU {r['occ_miou']:.4f}  sem mIoU {r['sem_miou']:.4f}  "
                f"occ ECE {r['occ_ece']:.4f}  sem ECE {r['sem_ece']:.4f}  "
                f"{r['ms_per_update']:.1f} ms/update"
            )


def eval_push_model(cfg: EvalPushConfig) -> None:
    from mem_maniskill.eval.push_eval import PRIVILEGED_ROWS
    from mem_maniskill.eval.push_eval import eval_push_model as run

    result = run(cfg)
    if cfg.json:
        print(json.dumps(result, indent=1))
    else:
        source = result.get("seeds") or result.get("data")
        print(f"{source}: {result['pushes']} pushes, {result['collisions']} collisions")
        for name in result["rows"]:
            r = result[name]
            shown = f"{name} †" if name in PRIVILEGED_ROWS else name
            print(
                f"  {shown:16s} occ mIoU {r['occ_miou']:.4f}  sem mIoU {r['sem_miou']:.4f}  "
                f"occ ECE {r['occ_ece']:.4f}  sem ECE {r['sem_ece']:.4f}"
            )
        if any(name in PRIVILEGED_ROWS for name in result["rows"]):
            print("  † privileged: reads the objects' true motions from the simulator (a bound)")


def run(cfg: RunConfig) -> None:
    from mem_maniskill.eval.run import run as run_episode

    log = run_episode(cfg)
    print(json.dumps({"out": str(cfg.out), **log.summary}))


def eval_planning(cfg: EvalPlanningConfig) -> None:
    from mem_maniskill.eval.planning_eval import evaluate

    print(Path(evaluate(cfg)["page"]).read_text())


def report(cfg: ReportConfig) -> None:
    from mem_maniskill.eval.report import run_report

    page = Path(run_report(cfg)["page"])
    print(page.read_text())
    print(f"wrote {page}, {page.with_suffix('.json')} and {page.with_suffix('')}/*.png")


def eval_reveal(cfg: EvalRevealConfig) -> None:
    from mem_maniskill.eval.reveal_eval import eval_reveal as run

    result = run(cfg)
    for seed, r in result["scenes"].items():
        if result["mode"] == "replay":
            for trial, e in r["episodes"].items():
                n = len(e["pushes"])
                print(f"{seed}/{trial}: hidden fraction {e['hidden']} after {n} pushes")
        else:
            best = r["best"]
            tail = (
                "no feasible push"
                if best is None
                else (
                    f"best {best['delta']:+.4f} ({best['deg']:.0f} deg, {best['length']} m), "
                    f"mean {r['mean_delta']:+.4f}"
                )
            )
            print(
                f"{seed}: hidden {r['hidden_before']:.4f}, {r['feasible']}/{r['candidates']} "
                f"feasible, {tail}, removal bound {r['removal_bound']:+.4f}"
            )
    print(json.dumps({k: v for k, v in result.items() if k != "scenes"}))


def eval_veto(cfg: EvalVetoConfig) -> None:
    from mem_maniskill.eval.veto_eval import eval_veto as run

    result = run(cfg)
    n = sum(len(p) for p in result["scenes"].values())
    print(f"{n} pushes of {len(result['scenes'])} scenes")
    print("| rule | falls vetoed (recall) | other pushes vetoed (false vetoes) |")
    print("|---|---|---|")
    for rule, row in result["rules"].items():
        a = row["all"]
        recall = "-" if a["recall"] is None else f"{a['recall']:.2f}"
        false = "-" if a["false_veto"] is None else f"{a['false_veto']:.3f}"
        print(
            f"| {rule} | {a['vetoed_falls']}/{a['falls']} ({recall}) | "
            f"{a['vetoed_others']}/{a['others']} ({false}) |"
        )


DESCRIPTION = (
    "mem: manipulation-enhanced semantic mapping of cluttered shelves, one subcommand per job. "
    "Add --debug anywhere to see an error's traceback."
)

COMMANDS = {
    "scene": (SceneConfig, scene),
    "scenes-hard": (ScenesHardConfig, scenes_hard),
    "demo": (DemoConfig, demo),
    "generate": (GenerateConfig, generate),
    "record-sequences": (RecordSequencesConfig, record_sequences),
    "train-cnabu": (TrainConfig, train_cnabu),
    "train-nbv": (TrainNBVConfig, train_nbv),
    "eval-belief": (EvalBeliefConfig, eval_belief),
    "eval-push-model": (EvalPushConfig, eval_push_model),
    "eval-reveal": (EvalRevealConfig, eval_reveal),
    "eval-veto": (EvalVetoConfig, eval_veto),
    "run": (RunConfig, run),
    "eval-planning": (EvalPlanningConfig, eval_planning),
    "report": (ReportConfig, report),
    "bench": (BenchConfig, bench),
}


INPUT_ERRORS = (
    ValueError,
    KeyError,
    FileNotFoundError,
    FileExistsError,
    NotADirectoryError,
    IsADirectoryError,
    yaml.YAMLError,
)
"""What the package raises for bad input (a config, a flag, a file): `main` prints one line."""


def _message(e: BaseException) -> str:
    """The error's message on one line; a KeyError of a bare key says that key is missing."""
    text = str(e.args[0]) if isinstance(e, KeyError) and e.args else str(e)
    if isinstance(e, KeyError) and text and " " not in text:
        text = f"missing key {text!r}"
    return " ".join(text.split()) or type(e).__name__


def main(args: list[str] | None = None) -> None:
    """Parse `args` (default: sys.argv) into one job's config and run it. Bad input (a
    ValueError, a missing file, ...) ends with one line `mem: error: ...` on stderr and exit
    status 2; `--debug`, anywhere on the line, shows the traceback instead."""
    argv = list(sys.argv[1:] if args is None else args)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    try:
        cfg = tyro.extras.subcommand_cli_from_dict(
            {k: c for k, (c, _) in COMMANDS.items()}, args=argv, description=DESCRIPTION
        )
        end_workers_on_sigterm()
        for config_type, job in COMMANDS.values():
            if isinstance(cfg, config_type):
                job(cfg)
                return
    except INPUT_ERRORS as e:
        if debug:
            raise
        print(f"mem: error: {_message(e)}", file=sys.stderr)
        raise SystemExit(2) from None
