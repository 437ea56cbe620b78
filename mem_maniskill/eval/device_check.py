"""The GPU check of the NBV env, run first on a machine with CUDA (`scripts/device_check.sh`).

MEM-ShelfNBV-v1 on the GPU simulator with N sub-scenes (N = 1, 16, 64, 256): env steps/s
(random views), peak GPU memory, the scaling efficiency (steps/s per sub-scene relative to
N = 1) and how far each feasible view's camera ended from its requested position (the
kinematic move must reach the GPU sim); the stages of one step at `--stage-envs` sub-scenes
(`mem bench nbv-env`'s table, against its references); then `mem bench sac` on the GPU
(the NBV agent's update at the paper's batch of 256, its stages and SB3's update). Each
env run has its own process and time limit, so one failure or hang does not hide the
others; the results are printed as one JSON object (and written to `--out` if given).
Without CUDA it says so and exits 0.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time

import torch


def _gpu_env(num_envs: int, steps: int):
    import gymnasium as gym

    import mem_maniskill  # noqa: F401
    from mem_maniskill.rl.nbv_env import ENV_ID

    return gym.make(
        ENV_ID,
        num_envs=num_envs,
        sim_backend="gpu",
        render_backend="gpu",
        max_episode_steps=2 * steps + 2,
    )


def _camera_error_mm(env, action) -> float | None:
    """Largest distance (mm) of a feasible view's camera from its requested position."""
    u = env.unwrapped
    a = torch.as_tensor(action, dtype=torch.float32).reshape(-1, 6)
    position, _ = u.nbv.view_space.to_world(a, u.task_config.shelf)
    error = (u.agent.camera_link.pose.p.cpu() - position).norm(dim=-1)[u._feasible.cpu()]
    return round(float(error.max()) * 1000, 3) if len(error) else None


def _env_rate(num_envs: int, steps: int, queue) -> None:
    try:
        torch.cuda.reset_peak_memory_stats()
        t = time.perf_counter()
        env = _gpu_env(num_envs, steps)
        env.reset(seed=0)
        make_s = time.perf_counter() - t
        env.step(env.action_space.sample())  # warm-up (first render)
        torch.cuda.synchronize()
        t = time.perf_counter()
        for _ in range(steps):
            action = env.action_space.sample()
            env.step(action)
        torch.cuda.synchronize()
        wall = time.perf_counter() - t
        feasible = float(env.unwrapped._feasible.float().mean())
        camera_error = _camera_error_mm(env, action)
        env.close()
        queue.put(
            {
                "num_envs": num_envs,
                "env_steps_per_s": round(num_envs * steps / wall, 2),
                "make_reset_s": round(make_s, 1),
                "feasible_last_step": round(feasible, 3),
                "camera_error_mm_max": camera_error,
                "torch_peak_gpu_mem_mb": round(torch.cuda.max_memory_allocated() / 2**20, 1),
                "device_used_mem_mb": round(
                    (torch.cuda.mem_get_info()[1] - torch.cuda.mem_get_info()[0]) / 2**20, 1
                ),
            }
        )
    except Exception as e:  # reported in the JSON, the other sizes still run
        queue.put({"num_envs": num_envs, "error": f"{type(e).__name__}: {e}"})


def _env_stages(num_envs: int, steps: int, queue) -> None:
    try:
        from mem_maniskill.eval.bench import nbv_step_stages, stage_table

        env = _gpu_env(num_envs, steps)
        env.reset(seed=0)
        env.step(env.action_space.sample())  # warm-up (first render)
        actions = [env.action_space.sample() for _ in range(steps)]
        stages = nbv_step_stages(env, actions, seed=0)
        env.close()
        print(stage_table(stages), flush=True)
        queue.put(stages)
    except Exception as e:
        queue.put({"num_envs": num_envs, "error": f"{type(e).__name__}: {e}"})


def _in_process(target, args: tuple, timeout: float, label: dict) -> dict:
    """Run `target(*args, queue)` in a fresh spawned process; its result, or an error."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(*args, queue))
    proc.start()
    proc.join(timeout)
    if proc.is_alive():
        proc.kill()
        return label | {"error": f"timeout after {timeout} s"}
    return queue.get() if not queue.empty() else label


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 64, 256])
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--stage-envs", type=int, default=16, help="sub-scenes of the stage table")
    p.add_argument("--timeout", type=float, default=100.0, help="seconds per run")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if not torch.cuda.is_available():
        print(json.dumps({"cuda": False, "message": "no CUDA: the GPU check was skipped"}))
        return 0
    result: dict = {"cuda": True, "device": torch.cuda.get_device_name(0), "sizes": []}
    for n in args.sizes:
        r = _in_process(_env_rate, (n, args.steps), args.timeout, {"num_envs": n})
        result["sizes"].append(r)
        print(json.dumps(r), flush=True)
    label = {"num_envs": args.stage_envs}
    result["stages"] = _in_process(_env_stages, (args.stage_envs, args.steps), args.timeout, label)
    ok = [r for r in result["sizes"] if "env_steps_per_s" in r]
    base = next((r["env_steps_per_s"] for r in ok if r["num_envs"] == 1), None)
    for r in ok:
        if base:
            r["scaling_efficiency"] = round(r["env_steps_per_s"] / (base * r["num_envs"]), 3)
    try:
        from mem_maniskill.eval.bench_sac import bench_sac

        result["sac"] = bench_sac(updates=20, device="cuda")
    except Exception as e:
        result["sac"] = {"error": f"{type(e).__name__}: {e}"}
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
