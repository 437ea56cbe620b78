"""`mem eval-reveal`: can a push reveal hidden objects in a scene at all?

Privileged and model-free: for each scene, the front-most objects are pushed (each candidate
from the reset scene) in a fan of directions and lengths; the feasible pushes are executed
physically and the scene's `hidden_fraction` (object cells no fixed-set view sees, ray-cast
through the true occupancy) is measured after each. The best candidate bounds what any push
sampler could reveal with one push. `--replay OUT/<method>` instead re-executes, from the
reset scene, the pushes an `mem eval-planning` run made and measures the hidden fraction
after each (the views in between do not move objects).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import torch
from tqdm import tqdm

from mem_maniskill.cnabu.generate import start_behind
from mem_maniskill.envs.shelf_env import make_shelf_env
from mem_maniskill.eval.belief_eval import parse_seeds
from mem_maniskill.eval.hardness import hidden_cells, hidden_fraction, hidden_share
from mem_maniskill.eval.visualize import reveal_figure
from mem_maniskill.fileio import write_json_atomic
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.planning.pushes import Push


@dataclass
class EvalRevealConfig:
    """`mem eval-reveal`: the hidden fraction after privileged pushes (or replayed ones)."""

    seeds: str = "200000,200001,200004,200008,200009,200010,200014,200015"
    """Scenes, 'A-B' inclusive or 'A,B,C' (default: the occlusion-heavy half of 200000-15)."""
    objects: int = 6
    """Front-most objects (smallest y) pushed."""
    directions_deg: tuple[float, ...] = (0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0)
    """Push directions in the board plane (0 = +x, 90 = +y, into the shelf)."""
    lengths: tuple[float, ...] = (0.08, 0.16)
    """Push lengths (m), within the push limits 0.05-0.25."""
    replay: Path | None = None
    """An eval-planning method folder (OUT/<method>): replay its episodes' pushes instead."""
    task: Path | None = None
    """Task spec YAML (default: tasks/shelf.yaml), e.g. tasks/shelf_sparse.yaml to ask the
    same question of another scene distribution."""
    out: Path = Path("runs/eval_reveal.json")
    """Per-scene results, written after each scene; scenes already there are skipped."""
    pictures: bool = False
    """replay: also write OUT_<seed>.png per scene (true labels, hidden object cells dark;
    reset scene, then after each push, the push in red)."""

    def validate(self) -> None:
        if self.objects < 1:
            raise ValueError(f"objects={self.objects}: must be >= 1")
        if not self.directions_deg or not self.lengths:
            raise ValueError("directions_deg and lengths: need at least one value each")
        bad = [v for v in self.lengths if not (0.05 <= v <= 0.25)]
        if bad:
            raise ValueError(f"lengths={list(self.lengths)}: allowed 0.05..0.25 m, got {bad}")
        if self.replay is not None and not self.replay.is_dir():
            raise FileNotFoundError(f"replay={self.replay}: not an eval-planning method folder")


def _fan(u, cfg: EvalRevealConfig) -> list[dict]:
    """Push candidates against the front-most objects, each starting behind its object
    (`start_behind`, as the training pushes do)."""
    objects = u.scene_objects()
    order = np.argsort([o["position"][1] for o in objects])[: cfg.objects]
    out = []
    for i in order:
        o = objects[int(i)]
        for deg in cfg.directions_deg:
            d = np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg))])
            start = start_behind(o, d)
            for length in cfg.lengths:
                out.append(
                    {
                        "object": int(i),
                        "deg": float(deg),
                        "length": float(length),
                        "start": start.tolist(),
                        "direction": d.tolist(),
                    }
                )
    return out


def _execute(u, push: dict) -> dict:
    res = u.execute_push(
        torch.tensor(push["start"]), torch.tensor(push["direction"]), push["length"]
    )[0]
    return {
        "executed": bool(res.executed),
        "fell": bool(res.fell or res.tipped),
        "moved_m": round(float(res.displacement.sum()), 4),
    }


def _fan_scene(env, seed: int, grid: GridSpec, cfg: EvalRevealConfig) -> dict:
    u = env.unwrapped
    before = hidden_fraction(u, grid)
    rows = []
    cands = _fan(u, cfg)
    for c in cands:
        try:
            feasible = u.plan_push(c["start"], c["direction"], c["length"]).feasible
        except ValueError:
            feasible = False
        if not feasible:
            continue
        ev = _execute(u, c)
        h = hidden_fraction(u, grid)
        rows.append(
            {k: c[k] for k in ("object", "deg", "length")}
            | ev
            | {"hidden": round(h, 4), "delta": round(h - before, 4)}
        )
        env.reset(seed=seed)  # every candidate starts from the same scene
    deltas = [r["delta"] for r in rows]
    return {
        "hidden_before": round(before, 4),
        "candidates": len(cands),
        "feasible": len(rows),
        "best": min(rows, key=lambda r: r["delta"]) if rows else None,
        "mean_delta": round(float(np.mean(deltas)), 4) if rows else None,
        "falls": sum(r["fell"] for r in rows),
        "pushes": rows,
    }


def _replay_scene(env, seed: int, grid: GridSpec, cfg: EvalRevealConfig) -> dict | None:
    steps = cfg.replay / str(seed) / "steps.jsonl"
    if not steps.is_file():
        return None
    pushes = [json.loads(line) for line in steps.read_text().splitlines() if line.strip()]
    pushes = [p for p in pushes if p["kind"] == "push"]
    u = env.unwrapped
    panels = [hidden_cells(u, grid)]
    rows = []
    for p in pushes:
        rows.append({"step": p["step"]} | _execute(u, p["push"]))
        panels.append(hidden_cells(u, grid))
    hidden = [round(hidden_share(*panel), 4) for panel in panels]
    if cfg.pictures and pushes:
        strokes = [
            Push(tuple(p["push"]["start"]), tuple(p["push"]["direction"]), p["push"]["length"])
            for p in pushes
        ]
        png = cfg.out.with_name(f"{cfg.out.stem}_{seed}.png")
        imageio.imwrite(png, reveal_figure(panels, strokes, grid))
    return {"hidden": hidden, "delta": round(hidden[-1] - hidden[0], 4), "pushes": rows}


def eval_reveal(cfg: EvalRevealConfig) -> dict:
    """Per-scene results and their means; resumes from and writes `cfg.out` after each scene."""
    cfg.validate()
    seeds = parse_seeds(cfg.seeds)
    path = Path(cfg.out)
    previous = json.loads(path.read_text()) if path.is_file() else {}
    done = previous.get("scenes", {})
    mode = "replay" if cfg.replay is not None else "fan"
    if done and previous.get("mode") != mode:
        raise ValueError(f"out={path}: holds results of another mode; use a new --out")
    path.parent.mkdir(parents=True, exist_ok=True)
    env = make_shelf_env(obs_mode="none", task_config=cfg.task)
    try:
        for seed in tqdm([s for s in seeds if str(s) not in done], desc="eval-reveal"):
            env.reset(seed=seed)
            grid = GridSpec.preset("coarse", env.unwrapped.task_config.shelf.interior_min)
            scene = (_replay_scene if mode == "replay" else _fan_scene)(env, seed, grid, cfg)
            if scene is not None:
                done[str(seed)] = scene
            write_json_atomic(path, {"mode": mode, "scenes": done})
    finally:
        env.close()
    result = {"mode": mode, "scenes": done, **_means(done, mode)}
    write_json_atomic(path, result)
    return result


def _means(scenes: dict, mode: str) -> dict:
    vals = list(scenes.values())
    if not vals:
        return {}
    if mode == "replay":
        with_push = [v for v in vals if v["pushes"]]
        return {
            "mean_delta": round(float(np.mean([v["delta"] for v in with_push])), 4)
            if with_push
            else None,
            "episodes_with_pushes": len(with_push),
        }
    fed = [v for v in vals if v["best"] is not None]
    rows = [r for v in vals for r in v["pushes"]]
    by_deg = {
        str(d): {
            "feasible": sum(r["deg"] == d for r in rows),
            "mean_delta": round(float(np.mean([r["delta"] for r in rows if r["deg"] == d])), 4),
        }
        for d in sorted({r["deg"] for r in rows})
    }
    return {
        "by_direction": by_deg,
        "mean_best_delta": round(float(np.mean([v["best"]["delta"] for v in fed])), 4)
        if fed
        else None,
        "mean_delta": round(float(np.mean([v["mean_delta"] for v in fed])), 4) if fed else None,
        "feasible_fraction": round(
            sum(v["feasible"] for v in vals) / max(1, sum(v["candidates"] for v in vals)), 4
        ),
    }
