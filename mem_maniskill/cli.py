"""`mem`: the command-line entry point, one subcommand per job (tyro)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Literal

import tyro

from mem_maniskill.cnabu.generate import GenerateConfig
from mem_maniskill.cnabu.train import TrainConfig
from mem_maniskill.eval.belief_eval import EvalBeliefConfig
from mem_maniskill.eval.demo import DemoConfig
from mem_maniskill.eval.planning_eval import EvalPlanningConfig
from mem_maniskill.eval.push_eval import EvalPushConfig
from mem_maniskill.eval.reveal_eval import EvalRevealConfig
from mem_maniskill.eval.run import RunConfig


@dataclass
class SceneConfig:
    """`mem scene`: build one scene and print its objects."""

    seed: int = 3
    """Scene seed."""
    json: bool = False
    """Print JSON instead of a table."""


@dataclass
class BenchConfig:
    """`mem bench fusion|env|vig|plan`: timings compared against a reference in the same run."""

    what: tyro.conf.Positional[Literal["fusion", "env", "vig", "plan"]]
    """fusion: ours vs Open3D VoxelBlockGrid on the same frames; env: reset and camera moves;
    vig: batched VIG of the 300 fixed views vs a per-ray reference; plan: view-selection,
    push-selection and iteration seconds of every method on one scene."""
    frames: int = 10
    """Frames (fusion) or camera moves (env) to time; vig: reference views = frames // 5."""
    stride: int = 16
    """vig: pixel stride of the cast rays."""
    seed: int = 3
    budget: int = 8
    """plan: steps per method."""
    device: str = "cpu"


def scene(cfg: SceneConfig) -> list[dict]:
    """Build the scene of `cfg.seed` (settled) and print each object."""
    from mem_maniskill.envs.shelf_env import make_shelf_env

    env = make_shelf_env(obs_mode="none")
    env.reset(seed=cfg.seed)
    objects = env.unwrapped.scene_objects()
    env.close()
    if cfg.json:
        print(
            json.dumps(
                {"seed": cfg.seed, "num_objects": len(objects), "objects": objects}, indent=1
            )
        )
    else:
        print(f"seed {cfg.seed}: {len(objects)} objects")
        for o in objects:
            p = o["position"]
            print(
                f"  {o['class_name']:16s} id {o['class_id']:2d}  x {p[0]:+.3f} y {p[1]:.3f} "
                f"z {p[2]:.3f}  yaw {math.degrees(o['yaw']):+7.1f} deg  size {o['size']}"
            )
    return objects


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

    jobs = {"fusion": b.bench_fusion, "env": b.bench_env, "vig": b.bench_vig, "plan": b.bench_plan}
    result = jobs[cfg.what](cfg)
    print(json.dumps(result, indent=1))


def generate(cfg: GenerateConfig) -> None:
    from mem_maniskill.cnabu.generate import generate as run

    manifest = run(cfg)
    print(json.dumps({"out": str(cfg.out), **manifest["counts"], "complete": manifest["complete"]}))


def train_cnabu(cfg: TrainConfig) -> None:
    from mem_maniskill.cnabu.train import train

    result = train(cfg)
    print(
        json.dumps({"out": result["out"], "best_val": result["best_val"], **result["history"][-1]})
    )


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
    from mem_maniskill.eval.push_eval import eval_push_model as run

    result = run(cfg)
    if cfg.json:
        print(json.dumps(result, indent=1))
    else:
        print(
            f"seeds {result['seeds']}: {result['pushes']} pushes, {result['collisions']} collisions"
        )
        for name in ("push_model", "rigid", "prior"):
            r = result[name]
            print(
                f"  {name:10s} occ mIoU {r['occ_miou']:.4f}  sem mIoU {r['sem_miou']:.4f}  "
                f"occ ECE {r['occ_ece']:.4f}  sem ECE {r['sem_ece']:.4f}"
            )


def run(cfg: RunConfig) -> None:
    from mem_maniskill.eval.run import run as run_episode

    log = run_episode(cfg)
    print(json.dumps({"out": str(cfg.out), **log.summary}))


def eval_planning(cfg: EvalPlanningConfig) -> None:
    from mem_maniskill.eval.planning_eval import evaluate

    evaluate(cfg)
    print((cfg.out / "results.md").read_text())


def eval_reveal(cfg: EvalRevealConfig) -> None:
    from mem_maniskill.eval.reveal_eval import eval_reveal as run

    result = run(cfg)
    for seed, r in result["scenes"].items():
        if result["mode"] == "replay":
            print(f"{seed}: hidden fraction {r['hidden']} after {len(r['pushes'])} pushes")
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


COMMANDS = {
    "scene": (SceneConfig, scene),
    "demo": (DemoConfig, demo),
    "generate": (GenerateConfig, generate),
    "train-cnabu": (TrainConfig, train_cnabu),
    "eval-belief": (EvalBeliefConfig, eval_belief),
    "eval-push-model": (EvalPushConfig, eval_push_model),
    "eval-reveal": (EvalRevealConfig, eval_reveal),
    "run": (RunConfig, run),
    "eval-planning": (EvalPlanningConfig, eval_planning),
    "bench": (BenchConfig, bench),
}


def main(args: list[str] | None = None) -> None:
    """Parse `args` (default: sys.argv) into one job's config and run it."""
    cfg = tyro.extras.subcommand_cli_from_dict({k: c for k, (c, _) in COMMANDS.items()}, args=args)
    for config_type, job in COMMANDS.values():
        if isinstance(cfg, config_type):
            job(cfg)
            return
