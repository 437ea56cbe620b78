"""Benchmarks that time our code against a reference in the same run (`mem bench ...`)."""

from __future__ import annotations

import os
import time
from dataclasses import replace

import numpy as np
import torch

from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.envs.config import ShelfTaskConfig
from mem_maniskill.envs.shelf_env import make_shelf_env
from mem_maniskill.geometry.views import view_sequence
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import (
    FusionConfig,
    free_space,
    fuse,
    occupied_voxels,
    surface_points,
    top_labels,
    update,
)
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.observation import Observation
from mem_maniskill.planning.records import StepRecord


def _capture_frames(seed: int, count: int) -> tuple[list[dict], object]:
    """Camera frames (640x480) of the first feasible views of the fixed set."""
    env = make_shelf_env()
    u = env.unwrapped
    env.reset(seed=seed)
    frames = []
    for position, target in view_sequence("fixed", u.task_config.shelf, seed):
        if u.move_camera(position[None], target[None])[0].feasible:
            frames.append({k: v.clone() for k, v in u.camera_frame().items()})
        if len(frames) == count:
            break
    grid = GridSpec.preset("paper", u.task_config.shelf.interior_min)
    env.close()
    return frames, grid


def _frame_ms(runs: dict, frames: int, repeats: int = 5, start=None) -> dict[str, float]:
    """Milliseconds per frame of each `runs[name](i)` over frames i < `frames`, in order,
    `repeats` passes (each after `start()` when given). The runs take turns on every frame,
    so all of them meet the same machine; each frame's fewest counts (the machine is shared:
    a frame's least disturbed run is the one that measures the code), averaged over frames."""
    best = {name: [float("inf")] * frames for name in runs}
    for _ in range(repeats):
        if start is not None:
            start()
        for i in range(frames):
            for name, run in runs.items():
                t = time.perf_counter()
                run(i)
                best[name][i] = min(best[name][i], time.perf_counter() - t)
    return {name: round(sum(b) / frames * 1000, 2) for name, b in best.items()}


def _open3d_runner(frames: list[dict], voxel_size: float, far: float, device: str = "CPU:0"):
    """(run(i), start()): Open3D's VoxelBlockGrid TSDF integration of frame i on an Open3D
    `device` ("CPU:0", "CUDA:0"), in order into the fresh grid each `start()` makes."""
    import open3d as o3d
    import open3d.core as o3c

    dev = o3c.Device(device)
    vbg = None

    def start() -> None:  # each pass integrates into a fresh grid, as a mapping run does
        nonlocal vbg
        vbg = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight"),
            attr_dtypes=(o3c.float32, o3c.float32),
            attr_channels=((1), (1)),
            voxel_size=voxel_size,
            block_resolution=16,
            block_count=100_000,
            device=dev,
        )

    prepared = []
    for f in frames:
        depth_mm = (f["depth"][0].cpu().numpy() * 1000).astype(np.uint16)
        prepared.append(
            (
                o3d.t.geometry.Image(o3c.Tensor(depth_mm).to(dev)),
                o3c.Tensor(f["intrinsics"][0].double().cpu().numpy()),
                o3c.Tensor(np.linalg.inv(f["cam_to_world"][0].double().cpu().numpy())),
            )
        )
    cuda = dev.get_type() == o3c.Device.DeviceType.CUDA

    def run(i: int) -> None:
        depth, k, extrinsic = prepared[i]
        blocks = vbg.compute_unique_block_coordinates(depth, k, extrinsic, 1000.0, far)
        vbg.integrate(blocks, depth, k, extrinsic, 1000.0, far)
        if cuda:
            o3c.cuda.synchronize()

    return run, start


def _open3d_ms(
    frames: list[dict], voxel_size: float, far: float, device: str = "CPU:0", repeats: int = 5
) -> float:
    """Milliseconds per frame of Open3D's integration of `frames` (`_open3d_runner`)."""
    run, start = _open3d_runner(frames, voxel_size, far, device)
    return _frame_ms({"open3d": run}, len(frames), repeats, start)["open3d"]


def sync_device(device: str) -> None:
    """Wait for the queued GPU work on `device` (nothing on the CPU): timings end there."""
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _ours_runners(frames: list[dict], grid, device: str) -> dict:
    """run(i) of our fusion + classical update of frame i (`all`), and of each phase alone
    (`surface_points`, `free_space`, `occupied_voxels`, `top_labels`, `update`)."""
    cfg = FusionConfig()
    obs = [Observation.from_frame(f, device) for f in frames]
    belief = Belief.prior(grid, NUM_CLASSES, device=device)
    points = [surface_points(o, grid, cfg) for o in obs]
    evidence = [fuse(o, grid, cfg) for o in obs]  # also the warm-up
    phases = {
        "all": lambda i: update(belief, fuse(obs[i], grid, cfg), cfg),
        "surface_points": lambda i: surface_points(obs[i], grid, cfg),
        "free_space": lambda i: free_space(obs[i], grid, cfg),
        "occupied_voxels": lambda i: occupied_voxels(points[i], grid),
        "top_labels": lambda i: top_labels(points[i], grid),
        "update": lambda i: update(belief, evidence[i], cfg),
    }
    return {name: _synced(run, device) for name, run in phases.items()}


def _synced(run, device: str, threads: int | None = None):
    """`run` with the device synchronised after it and, when given, `threads` torch threads."""

    def timed(i: int) -> None:
        if threads is not None:
            torch.set_num_threads(threads)
        run(i)
        sync_device(device)

    return timed


def bench_fusion(cfg) -> dict:
    """Ours (Beta/Dirichlet evidence and update on the 5 mm grid) vs Open3D VoxelBlockGrid
    (TSDF, 5 mm, its own threads) integrating the same 640x480 frames, taking turns on each
    frame; a frame's time is its best of 5 passes. On the CPU ours runs with 1 and 2 torch
    threads (1 is the choice: per-frame ops on a shared 2-core machine lose more to
    contention than a second thread gains); on CUDA ours and, when its build has CUDA,
    Open3D run there too. Per-phase times (1 thread, or CUDA) are measured apart."""
    frames, grid = _capture_frames(cfg.seed, cfg.frames)
    far = FusionConfig().far
    prev = torch.get_num_threads()
    try:
        ours = _ours_runners(frames, grid, cfg.device)
        cuda = cfg.device.startswith("cuda")
        runs, starts = {}, []
        for dev in ["CPU:0"] + (["CUDA:0"] if cuda and _open3d_has_cuda() else []):
            run, start = _open3d_runner(frames, grid.voxel_size, far, dev)
            runs[f"open3d_{dev.split(':')[0].lower()}"] = run
            starts.append(start)
        if cuda:
            runs["ours_cuda"] = ours["all"]
        else:
            for n in (1, 2):
                runs[f"ours_{n}_thread"] = _synced(ours["all"], cfg.device, n)
        ms = _frame_ms(runs, len(frames), start=lambda: [s() for s in starts])
        torch.set_num_threads(1)
        phases = _frame_ms({k: v for k, v in ours.items() if k != "all"}, len(frames))
    finally:
        torch.set_num_threads(prev)
    ref = {k: v for k, v in ms.items() if k.startswith("open3d")}
    mine = {k[len("ours_") :]: v for k, v in ms.items() if k.startswith("ours")}
    return {
        "frames": len(frames),
        "resolution": list(frames[0]["depth"].shape[1:]),
        "voxel_size": grid.voxel_size,
        "grid_shape": list(grid.shape),
        "device": cfg.device,
        "open3d_ms_per_frame": ref,
        "ours_ms_per_frame": mine,
        "ratio_vs_open3d": {
            f"{k}_vs_{r}": round(v / ref[r], 3) for k, v in mine.items() for r in ref
        },
        "phase_ms": phases,
        "load_average": [round(v, 2) for v in os.getloadavg()],
    }


def _open3d_has_cuda() -> bool:
    import open3d.core as o3c

    return o3c.cuda.is_available()


def _push_plans_ms(u, reference, count: int) -> dict:
    """Milliseconds per push plan (`plan_push`) of ours and the reference planner on `count`
    candidates of `mem eval-reveal`'s fan in the current scene, from the arm's current
    configuration, and how often their verdicts agree."""
    from mem_maniskill.envs.pushing import plan_push
    from mem_maniskill.eval.reveal_eval import EvalRevealConfig
    from mem_maniskill.eval.reveal_fan import fan_candidates
    from mem_maniskill.geometry.push import validate_push

    shelf, pc = u.task_config.shelf, u.push_config
    cands = []
    for c in fan_candidates(u, EvalRevealConfig().fan()):
        start, d = torch.tensor(c["start"]).float(), torch.tensor(c["direction"]).float()
        try:
            validate_push(start, d, c["length"], 0, pc, shelf)
        except ValueError:
            continue
        cands.append((start, d, c["length"]))
    cands = cands[:: max(1, len(cands) // count)][:count]
    problem = u.push_problem()
    times: dict[str, float] = {"ours": 0.0, "reference": 0.0}
    agree = feasible = 0
    for start, d, length in cands:
        verdicts = []
        for name, planner in (("ours", u._planner), ("reference", reference)):
            t = time.perf_counter()
            verdicts.append(plan_push(replace(problem, planner=planner), start, d, length).feasible)
            times[name] += time.perf_counter() - t
        agree += verdicts[0] == verdicts[1]
        feasible += verdicts[0]
    n = max(1, len(cands))
    return {
        "push_plan_ms": round(times["ours"] / n * 1000, 1),
        "push_plan_reference_ms": round(times["reference"] / n * 1000, 1),
        "push_plan_speedup": round(times["reference"] / max(times["ours"], 1e-9), 1),
        "push_candidates": len(cands),
        "push_feasible": feasible,
        "push_feasibility_agrees_with_reference": agree,
    }


def bench_env(cfg) -> dict:
    """Reset (scene rebuild + settling) time, and seconds per camera move (plan + execute) and
    per render of the wrist camera, at the configured camera resolution. Planning is timed
    against the reference planner (iterative IK from 25 seeds, every sphere pair tested) on
    the same requests; both must agree on feasibility. Push planning likewise, on `frames`
    candidates of the reveal fan, against the iterative-IK reference."""
    from mem_maniskill.envs.config import MotionConfig
    from mem_maniskill.envs.motion import MotionPlanner

    env = make_shelf_env()
    u = env.unwrapped
    resets = []
    for s in range(3):
        t = time.perf_counter()
        env.reset(seed=cfg.seed + s)
        resets.append(time.perf_counter() - t)
    u.camera_frame()  # the first render builds the render pipeline (seconds): not timed
    reference = MotionPlanner(u.device, MotionConfig(ik="iterative", broad_phase=False))
    plan, plan_ref, move, render, feasible, agree = [], [], [], [], 0, 0
    views = view_sequence("fixed", u.task_config.shelf, cfg.seed)
    for _ in range(cfg.frames):
        position, target = next(views)
        t = time.perf_counter()
        ours = u.plan_camera_move(position, target)
        plan.append(time.perf_counter() - t)
        qpos, world = u.agent.robot.get_qpos()[0], u.collision_world()
        t = time.perf_counter()
        ref = reference.plan_look_at(qpos, position, target, world)
        plan_ref.append(time.perf_counter() - t)
        agree += ours.feasible == ref.feasible
        t = time.perf_counter()
        feasible += u.move_camera(position[None], target[None])[0].feasible
        move.append(time.perf_counter() - t)
        t = time.perf_counter()
        u.camera_frame()
        render.append(time.perf_counter() - t)
    pushes = _push_plans_ms(u, MotionPlanner(u.device, MotionConfig(ik="iterative")), cfg.frames)
    env.close()
    return {
        "reset_s": round(float(np.mean(resets)), 3),
        "plan_s": round(float(np.mean(plan)), 4),
        "plan_reference_s": round(float(np.mean(plan_ref)), 4),
        "plan_speedup": round(float(np.mean(plan_ref) / np.mean(plan)), 1),
        "feasibility_agrees_with_reference": int(agree),
        "move_s": round(float(np.mean(move)), 3),
        "render_s": round(float(np.mean(render)), 3),
        "step_s": round(float(np.mean(move) + np.mean(render)), 3),
        "moves": cfg.frames,
        "feasible": int(feasible),
        "camera": [u.task_config.camera.width, u.task_config.camera.height],
    } | pushes


def bench_vig(cfg) -> dict:
    """VIG of the 300 fixed views on a 5 mm belief (the demo's belief after 4 views): batched
    torch vs the per-ray reference (timed on a few views, scaled to 300)."""
    from mem_maniskill.geometry.camera import look_at_pose
    from mem_maniskill.geometry.views import fixed_views
    from mem_maniskill.planning.vig import VIGConfig, vig, vig_reference

    frames, grid = _capture_frames(cfg.seed, 4)
    belief = Belief.prior(grid, NUM_CLASSES)
    for f in frames:
        belief = update(belief, fuse(Observation.from_frame(f), grid))
    task = ShelfTaskConfig.default()
    pos, tgt = fixed_views(task.shelf)
    poses = look_at_pose(pos, tgt).to(cfg.device)
    vcfg = VIGConfig(camera=task.camera, stride=cfg.stride)  # at the sensor's resolution
    p = belief.occupancy_prob().to(cfg.device)
    vig(p, poses[:2], grid, vcfg)  # warm-up
    start = time.perf_counter()
    gains = vig(p, poses, grid, vcfg)
    ours = (time.perf_counter() - start) * 1000
    n_ref = max(1, cfg.frames // 5)
    start = time.perf_counter()
    ref = vig_reference(p[0].cpu(), poses[:n_ref].cpu(), grid, vcfg)
    ref_ms = (time.perf_counter() - start) * 1000 * len(poses) / n_ref
    return {
        "views": len(poses),
        "grid_shape": list(grid.shape),
        "stride": cfg.stride,
        "rays_per_view": (vcfg.camera.width // cfg.stride) * (vcfg.camera.height // cfg.stride),
        "ms_per_300_views": round(ours, 1),
        "reference_ms_per_300_views": round(ref_ms, 1),
        "reference_views_timed": n_ref,
        "ratio": round(ours / ref_ms, 5),
        "max_abs_diff_vs_reference": round(float((gains[0, :n_ref].cpu() - ref).abs().max()), 6),
        "best_view": int(gains[0].argmax()),
    }


def _same_selections(steps: list[StepRecord], reference: list[StepRecord]) -> tuple[bool, float]:
    """Whether two runs of one episode took the same actions, and the largest difference of
    their push gains (VIG_push of every candidate, VIG_nbv of the best view)."""
    same, diff = len(steps) == len(reference), 0.0
    for a, b in zip(steps, reference):
        same &= a.kind == b.kind and a.push == b.push
        same &= len(a.vig_push) == len(b.vig_push)
        pairs = list(zip(a.vig_push, b.vig_push))
        if a.vig_best_view is not None and b.vig_best_view is not None:
            pairs.append((a.vig_best_view, b.vig_best_view))
        diff = max([diff] + [abs(x - y) for x, y in pairs])
    return bool(same), diff


def bench_plan(cfg) -> dict:
    """Mean view-selection, push-selection and iteration seconds of every mapping method (or
    `cfg.methods`) on scene `cfg.seed` over `cfg.budget` steps; ratios against
    POMDP-CNABU-Push (the paper's reference pipeline) in the same run. Each pushing method
    runs again with the per-candidate push selection (`SelectorConfig(batched=False)`: push
    plans, push CNABU and dense VIG one candidate at a time): its push-selection seconds, the
    speedup, and whether both took the same actions with the same gains."""
    from dataclasses import replace

    from mem_maniskill.eval.episode import scored_episode
    from mem_maniskill.planning.loop import METHODS, EpisodeConfig

    ep = EpisodeConfig(device=cfg.device)
    if cfg.policy is not None:
        ep.policy = ep.privileged_policy = cfg.policy
    for name in cfg.methods:
        if name not in METHODS:
            raise ValueError(f"methods: {name!r} is not a method; allowed {', '.join(METHODS)}")
    # The RL methods run when their policy files exist (shipped, or given with --policy).
    names = [
        n
        for n in (cfg.methods or METHODS)
        if METHODS[n].views != "rl" or ep.policy_path(METHODS[n].policy == "privileged").is_file()
    ]
    env = make_shelf_env(camera_width=ep.camera_width, camera_height=ep.camera_height)
    out: dict = {"seed": cfg.seed, "budget": cfg.budget, "threads": torch.get_num_threads()}
    out["skipped_without_policy_file"] = [n for n in (cfg.methods or METHODS) if n not in names]
    keys = ("view_selection_s", "push_selection_s", "iteration_s")
    reference = replace(ep, selector=replace(ep.selector, batched=False))
    for name in names:
        log = scored_episode(cfg.seed, name, cfg.budget, ep, env)
        s = log.summary
        out[name] = {k: None if s[k] is None else round(s[k], 4) for k in keys}
        out[name] |= {"steps": s["steps"], "num_pushes": s["num_pushes"]}
        if METHODS[name].pushes == "none":
            continue
        ref = scored_episode(cfg.seed, name, cfg.budget, reference, env)
        t, t_ref = s["push_selection_s"], ref.summary["push_selection_s"]
        same, diff = _same_selections(log.steps, ref.steps)
        out[name] |= {
            "push_selection_s_per_step": [st.push_selection_s for st in log.steps],
            "push_selection_s_reference": None if t_ref is None else round(t_ref, 4),
            "push_selection_s_reference_per_step": [st.push_selection_s for st in ref.steps],
            "push_selection_speedup": round(t_ref / t, 2) if t and t_ref else None,
            "same_actions_as_reference": same,
            "max_vig_diff_vs_reference": round(diff, 4),
        }
    env.close()
    if "pomdp-cnabu-push" in out:
        ref = out["pomdp-cnabu-push"]
        for name in names:
            out[name]["ratio_vs_pomdp_cnabu_push"] = {
                k: round(out[name][k] / ref[k], 3) if out[name][k] and ref[k] else None
                for k in keys
            }
    out["load_average"] = [round(v, 2) for v in os.getloadavg()]
    return out


NBV_STAGES = ("camera-move planning", "render", "fusion", "CNABU update", "get_info/obs build")
"""What a MEM-ShelfNBV-v1 step spends its time on; the rest of the step is 'other'."""


class StageClock:
    """Exclusive seconds per stage of nested calls, by wrapping the methods that do each stage
    on their instances (the classes stay untouched; `unwrap` restores the instances).
    `sync` (e.g. `torch.cuda.synchronize`) runs at each clock reading, so that queued GPU
    work counts for the stage that queued it."""

    def __init__(self, stages: tuple[str, ...], sync=None):
        self.seconds = dict.fromkeys(stages, 0.0)
        self._sync = sync or (lambda: None)
        self._open: list[float] = []  # seconds spent in calls nested in each open call
        self._wrapped: list[tuple[object, str]] = []

    def wrap(self, obj: object, name: str, stage: str, keep: list | None = None) -> None:
        """Time `obj.name` as `stage` (less the stages called inside it); append each result
        to `keep` when given."""
        inner = getattr(obj, name)

        def timed(*args, **kwargs):
            self._open.append(0.0)
            self._sync()
            start = time.perf_counter()
            try:
                result = inner(*args, **kwargs)
            finally:
                self._sync()
                spent = time.perf_counter() - start
                self.seconds[stage] += spent - self._open.pop()
                if self._open:
                    self._open[-1] += spent
            if keep is not None:
                keep.append(result)
            return result

        setattr(obj, name, timed)
        self._wrapped.append((obj, name))

    def unwrap(self) -> None:
        for obj, name in reversed(self._wrapped):
            delattr(obj, name)
        self._wrapped.clear()


def _timed_steps(env, actions: list) -> float:
    device = str(env.unwrapped.device)
    sync_device(device)
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    sync_device(device)
    return time.perf_counter() - t


def nbv_step_stages(env, actions: list, seed: int) -> dict:
    """Milliseconds per MEM-ShelfNBV-v1 step of each stage (`NBV_STAGES`, and 'other') over
    `actions` from a reset of scene `seed`, and in the same run the references: the same
    steps without the clock (the cost of timing them) and Open3D's VoxelBlockGrid (CPU)
    integration of the steps' frames on the same grid (the fusion stage's)."""
    u = env.unwrapped
    env.reset(seed=seed)
    plain = _timed_steps(env, actions)
    env.reset(seed=seed)
    sync = torch.cuda.synchronize if str(u.device).startswith("cuda") else None
    clock, frames = StageClock(NBV_STAGES, sync), []
    for obj, name, stage in (
        (u, "plan_camera_move", "camera-move planning"),
        (u, "observe", "fusion"),
        (u._updater, "update", "CNABU update"),
        (u, "get_info", "get_info/obs build"),
        (u, "get_obs", "get_info/obs build"),
    ):
        clock.wrap(obj, name, stage)
    clock.wrap(u, "camera_frame", "render", keep=frames)
    try:
        total = _timed_steps(env, actions)
    finally:
        clock.unwrap()
    n = len(actions)
    ms = {k: v / n * 1000 for k, v in clock.seconds.items()}
    ms["other"] = total / n * 1000 - sum(ms.values())
    # Open3D integrates a step's frames one by one: env 0's timed (once each, as the steps
    # were), times the number of envs.
    frames = [{k: v[:1] for k, v in f.items() if k != "rgb"} for f in frames]
    o3d_ms = _open3d_ms(frames, u.grid.voxel_size, u._fusion.far, repeats=1) * u.num_envs
    step_ms, plain_ms = total / n * 1000, plain / n * 1000
    return {
        "steps": n,
        "num_envs": u.num_envs,
        "device": str(u.device),
        "threads": torch.get_num_threads(),
        "camera": [u.task_config.camera.width, u.task_config.camera.height],
        "grid_shape": list(u.grid.shape),
        "stage_ms": {k: round(v, 2) for k, v in ms.items()},
        "stage_share": {k: round(v / step_ms, 3) for k, v in ms.items()},
        "step_ms": round(step_ms, 2),
        "reference_step_ms_uninstrumented": round(plain_ms, 2),
        "reference_open3d_fusion_ms": round(o3d_ms, 2),
        "ratio_step_vs_uninstrumented": round(step_ms / plain_ms, 3),
        "ratio_fusion_vs_open3d": round(ms["fusion"] / o3d_ms, 3),
    }


def stage_table(stages: dict) -> str:
    """`nbv_step_stages`' result as a text table: each stage's ms per step and share, beside
    its reference of the same run."""
    reference = {
        "fusion": f"Open3D VoxelBlockGrid {stages['reference_open3d_fusion_ms']:.2f} ms "
        f"(ratio {stages['ratio_fusion_vs_open3d']:.2f})",
        "total": f"uninstrumented step {stages['reference_step_ms_uninstrumented']:.2f} ms "
        f"(ratio {stages['ratio_step_vs_uninstrumented']:.2f})",
    }
    cam, grid = stages["camera"], stages["grid_shape"]
    lines = [
        f"MEM-ShelfNBV-v1 step: {stages['steps']} random views x {stages['num_envs']} env(s) "
        f"on {stages['device']}, camera {cam[0]}x{cam[1]}, grid {'x'.join(map(str, grid))}, "
        f"{stages['threads']} torch thread(s)",
        f"{'stage':<22}{'ms/step':>9}{'share':>8}  reference (same run)",
    ]
    rows = [(k, stages["stage_ms"][k], stages["stage_share"][k]) for k in stages["stage_ms"]]
    for name, ms, share in rows + [("total", stages["step_ms"], 1.0)]:
        lines.append(f"{name:<22}{ms:>9.2f}{share:>8.1%}  {reference.get(name, '')}".rstrip())
    return "\n".join(lines)


def camera_check_disagreement(env, actions: list, seed: int) -> dict:
    """How often the training mode's camera-move check ("goal") and the exact one ("path")
    disagree: both plan each of `actions` from the states of a reset of scene `seed` that
    the exact steps reach (env 0)."""
    u = env.unwrapped
    env.reset(seed=seed)
    counts = {"both_feasible": 0, "both_infeasible": 0, "goal_only": 0, "path_only": 0}
    for a in actions:
        position, target = u.nbv.view_space.to_world(
            torch.as_tensor(a, dtype=torch.float32).reshape(-1, 6), u.task_config.shelf
        )
        exact = u.plan_camera_move(position[0], target[0], 0, "path").feasible
        goal = u.plan_camera_move(position[0], target[0], 0, "goal").feasible
        key = {(True, True): "both_feasible", (False, False): "both_infeasible"}
        counts[key.get((goal, exact), "goal_only" if goal else "path_only")] += 1
        env.step(a)
    n = len(actions)
    return counts | {
        "views": n,
        "disagreement": round((n - counts["both_feasible"] - counts["both_infeasible"]) / n, 4),
    }


def _nbv_steps(steps: int, seed: int, stages: bool, camera_check: str = "path") -> dict:
    """Steps/s and reset seconds of one MEM-ShelfNBV-v1 process taking random views, and with
    `stages` the stages of its step (`nbv_step_stages`) and, in the exact mode, the rate at
    which the training mode's check disagrees with it (`camera_check_disagreement`)."""
    from mem_maniskill.rl.train import make_nbv_env

    torch.set_num_threads(1)
    env = make_nbv_env(budget=steps + 1, reward="uncertainty", camera_check=camera_check)
    env.reset(seed=seed)
    env.step(env.action_space.sample())  # first render compiles the pipeline
    t = time.perf_counter()
    env.reset(seed=seed + 1)
    reset = time.perf_counter() - t
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    out = {"rate": steps / _timed_steps(env, actions), "reset_s": reset}
    if stages:
        out["stages"] = nbv_step_stages(env, actions, seed + 1)
        if camera_check == "path":
            out["disagreement"] = camera_check_disagreement(env, actions, seed + 1)
    env.close()
    return out


def _nbv_processes(cfg, camera_check: str) -> dict:
    """`_nbv_steps` in one process (with its stage table) and in two at once (forkserver
    workers): the CPU 'parallel sub-scenes' scaling of one camera-check mode."""
    import multiprocessing as mp

    ctx = mp.get_context("forkserver")
    out: dict = {}
    for n in (1, 2):
        with ctx.Pool(n) as pool:
            t = time.perf_counter()
            jobs = [(cfg.frames, cfg.seed + 10 * i, n == 1, camera_check) for i in range(n)]
            res = pool.starmap(_nbv_steps, jobs)
            wall = time.perf_counter() - t
        rates = [r["rate"] for r in res]
        out[f"{n}_process"] = {
            "steps_per_s_per_process": [round(r, 2) for r in rates],
            "steps_per_s_total": round(sum(rates), 2),
            "reset_s": round(float(np.mean([r["reset_s"] for r in res])), 3),
            "wall_s": round(wall, 1),
        }
        if n == 1:
            out["stages"] = res[0]["stages"]
            print(f"camera check {camera_check!r}:\n" + stage_table(out["stages"]), flush=True)
            if "disagreement" in res[0]:
                out["disagreement"] = res[0]["disagreement"]
    one, two = out["1_process"]["steps_per_s_total"], out["2_process"]["steps_per_s_total"]
    out["scaling_efficiency_2"] = round(two / (2 * one), 3)
    return out


def bench_nbv_env(cfg) -> dict:
    """MEM-ShelfNBV-v1 env steps/s (random actions, belief by the observation CNABU) in one
    process and in two at once, for the exact camera-move check (the reference) and the
    training mode's goal check, with their ratio and the rate at which the two checks
    disagree on the same views."""
    out: dict = {"steps_per_process": cfg.frames}
    for check in ("path", "goal"):
        out[check] = _nbv_processes(cfg, check)
    rate = {k: out[k]["1_process"]["steps_per_s_total"] for k in ("path", "goal")}
    out["ratio_goal_vs_path_1_process"] = round(rate["goal"] / rate["path"], 3)
    d = out["path"]["disagreement"]
    print(
        f"1 process: {rate['path']:.2f} steps/s exact (path), {rate['goal']:.2f} goal check "
        f"(ratio {out['ratio_goal_vs_path_1_process']:.2f}); 2 processes: scaling "
        f"{out['path']['scaling_efficiency_2']:.2f} / {out['goal']['scaling_efficiency_2']:.2f}; "
        f"checks disagree on {d['disagreement']:.1%} of {d['views']} views "
        f"({d['goal_only']} feasible only by the goal check)",
        flush=True,
    )
    out["policy"] = bench_policy(cfg.policy) if cfg.policy is not None else None
    out["load_average"] = [round(v, 2) for v in os.getloadavg()]
    return out


def bench_policy(path, calls: int = 50) -> dict:
    """Milliseconds of one view selection by a trained policy: the observation of a belief
    (enriched map, history) and the actor's deterministic action, as RL-CNABU-View does;
    and the same when that view repeats an executed one (the policy's draws are checked,
    `RepeatAvoidance.policy_samples`)."""
    from mem_maniskill.planning.proposers import ViewCandidate
    from mem_maniskill.planning.rl_views import RLViews

    shelf = ShelfTaskConfig.default().shelf
    grid = GridSpec.preset("coarse", shelf.interior_min)
    views = RLViews(shelf, grid, path)
    belief = Belief.prior(grid, NUM_CLASSES)
    belief.alpha[..., :5] += 3  # not the prior: a map with some evidence

    def timed() -> list[float]:
        views.view_for(belief)  # warm-up
        times = []
        for _ in range(calls):
            t = time.perf_counter()
            views.view_for(belief)
            times.append(time.perf_counter() - t)
        return times

    times = timed()
    views.executed.append(ViewCandidate(*views.view_for(belief)))  # its view is now a repeat
    again = timed()
    return {
        "path": str(path),
        "view_selection_ms_mean": round(float(np.mean(times)) * 1000, 2),
        "view_selection_ms_median": round(float(np.median(times)) * 1000, 2),
        "repeat_view_selection_ms_mean": round(float(np.mean(again)) * 1000, 2),
        "policy_samples": views.repeats.policy_samples,
        "threads": torch.get_num_threads(),
    }
