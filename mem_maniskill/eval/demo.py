"""The demo episode: move the wrist camera through N views of one shelf, fuse each frame into
the evidential belief, and write metrics, maps and an off-screen video."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import imageio.v2 as imageio
import numpy as np
from tqdm import tqdm

from mem_maniskill.cnabu.inference import (
    ClassicalUpdater,
    CNABUUpdater,
    load_observation_updater,
)
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.envs.motion import ArmMove
from mem_maniskill.envs.shelf_env import make_shelf_env
from mem_maniskill.eval.visualize import (
    belief_image,
    label_image,
    scalar_image,
    side_by_side,
    upscale,
)
from mem_maniskill.fileio import config_json, write_json_atomic
from mem_maniskill.geometry.views import view_sequence
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import FusionConfig
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import GroundTruth
from mem_maniskill.mapping.metrics import map_metrics
from mem_maniskill.planning.loop import view_update


@dataclass
class DemoConfig:
    """`mem demo`: one episode of camera views, each fused into the evidential belief."""

    seed: int = 3
    """Scene seed."""
    steps: int = 12
    """Number of views."""
    out: Path = Path("runs/demo")
    """Output folder (metrics.json, rollout.mp4, PNGs, belief.npz, gt.npz)."""
    views: Literal["fixed", "random"] = "fixed"
    """Fixed view set in spread-out order, or random actions of the 6D view space."""
    grid: Literal["paper", "coarse"] = "paper"
    """Map resolution of the classical updater: 5 mm (paper) or 1 cm (coarse)."""
    updater: Literal["classical", "cnabu"] = "classical"
    """Belief update: classical fusion, or the learned CNABU (on the grid it was trained for)."""
    weights: Path | None = None
    """CNABU checkpoint (default: the shipped assets/weights/cnabu_obs.pt)."""
    camera_width: int = 640
    camera_height: int = 480
    video: bool = True
    """Write rollout.mp4 (renders during camera moves: slower)."""
    frame_every: int = 3
    """Video: keep every n-th control step of a camera move (about 25 steps each)."""
    device: str = "cpu"
    """Torch device of the map."""


def _updater(cfg: DemoConfig, interior_min) -> ClassicalUpdater | CNABUUpdater:
    """The belief update the config names (the CNABU on the grid it was trained for)."""
    if cfg.updater == "cnabu":
        return load_observation_updater(cfg.weights, cfg.device)
    return ClassicalUpdater(GridSpec.preset(cfg.grid, interior_min))


def _step_row(
    step: int, move: ArmMove, position, target, metrics: dict[str, float], seconds: float
) -> dict:
    """One view's line of metrics.json."""
    return {
        "step": step + 1,
        "feasible": move.feasible,
        "reason": move.reason,
        "position": [round(float(v), 4) for v in position],
        "target": [round(float(v), 4) for v in target],
        **{k: round(v, 5) for k, v in metrics.items()},
        "seconds": round(seconds, 3),
    }


def _write_maps(
    out: Path, belief: Belief, gt: GroundTruth, gt_img: np.ndarray, grid: GridSpec
) -> None:
    """The final belief and ground truth (npz) and their pictures (PNG; `gt_img`: the
    ground truth's label image)."""
    belief.save_npz(out / "belief.npz", grid)
    gt.save_npz(out / "gt.npz", grid)
    imageio.imwrite(out / "belief_semantic.png", upscale(belief_image(belief), 320))
    imageio.imwrite(
        out / "belief_uncertainty.png",
        upscale(scalar_image(belief.semantic_uncertainty()[0], 1.0), 320),
    )
    occ_u = belief.occupancy_uncertainty()[0].mean(dim=-1)
    imageio.imwrite(
        out / "belief_occupancy_uncertainty.png", upscale(scalar_image(occ_u, 1 / 12), 320)
    )
    imageio.imwrite(out / "gt_semantic.png", upscale(gt_img, 320))


def run_demo(cfg: DemoConfig) -> list[dict]:
    """Run the demo episode and write its artefacts; returns the per-step metrics."""
    if cfg.steps < 1:
        raise ValueError(f"steps={cfg.steps}: must be >= 1")
    if cfg.frame_every < 1:
        raise ValueError(f"frame_every={cfg.frame_every}: must be >= 1")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    env = make_shelf_env(
        camera_width=cfg.camera_width, camera_height=cfg.camera_height, render_mode="rgb_array"
    )
    u = env.unwrapped
    env.reset(seed=cfg.seed)
    updater = _updater(cfg, u.task_config.shelf.interior_min)
    grid = updater.grid
    gt = u.scene_ground_truth(grid)
    belief = Belief.prior(grid, NUM_CLASSES, device=cfg.device)
    fusion = FusionConfig(near=u.task_config.camera.near, far=u.task_config.camera.far)
    candidates = view_sequence(cfg.views, u.task_config.shelf, cfg.seed)

    frames: list[np.ndarray] = []
    gt_img = label_image(gt.semantics)

    def record(k: int) -> None:
        if k % cfg.frame_every:
            return
        cam = u.camera_frame()["rgb"][0].cpu().numpy()
        maps = np.concatenate([upscale(belief_image(belief), 240), upscale(gt_img, 240)], axis=0)
        frames.append(side_by_side([u.render()[0].cpu().numpy(), cam, maps]))

    steps: list[dict] = []
    metrics0 = map_metrics(belief, gt)
    for step in tqdm(range(cfg.steps), desc=f"demo seed {cfg.seed}", unit="view"):
        position, target = next(candidates)
        t0 = time.perf_counter()
        done = view_update(
            u, updater, belief, position, target, fusion, cfg.device, record if cfg.video else None
        )
        belief = done.belief
        m = map_metrics(belief, gt)
        steps.append(_step_row(step, done.move, position, target, m, time.perf_counter() - t0))
        if cfg.video:
            record(-1)
        write_json_atomic(
            out / "metrics.json", {"config": config_json(cfg), "initial": metrics0, "steps": steps}
        )

    _write_maps(out, belief, gt, gt_img, grid)
    if cfg.video and frames:
        imageio.mimsave(out / "rollout.mp4", frames, fps=8, macro_block_size=1)
    env.close()
    return steps
