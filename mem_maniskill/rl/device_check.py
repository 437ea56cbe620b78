"""The GPU check of the NBV env, run first on a machine with CUDA (`scripts/device_check.sh`).

MEM-ShelfNBV-v1 on the GPU simulator with N sub-scenes (N = 1, 16, 64, 256): env steps/s
(random views), peak GPU memory and the scaling efficiency (steps/s per sub-scene relative
to N = 1), then SAC gradient steps on the GPU with the paper's batch of 256. Each N runs in
its own process with a time limit, so one failure or hang does not hide the others; the
results are printed as one JSON object (and written to `--out` if given). Without CUDA it
says so and exits 0.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time

import torch


def _env_rate(num_envs: int, steps: int, queue) -> None:
    try:
        import gymnasium as gym

        import mem_maniskill  # noqa: F401
        from mem_maniskill.rl.nbv_env import ENV_ID

        torch.cuda.reset_peak_memory_stats()
        t = time.perf_counter()
        env = gym.make(
            ENV_ID,
            num_envs=num_envs,
            sim_backend="gpu",
            render_backend="gpu",
            max_episode_steps=steps + 2,
        )
        env.reset(seed=0)
        make_s = time.perf_counter() - t
        env.step(env.action_space.sample())  # warm-up (first render)
        torch.cuda.synchronize()
        t = time.perf_counter()
        for _ in range(steps):
            env.step(env.action_space.sample())
        torch.cuda.synchronize()
        wall = time.perf_counter() - t
        feasible = float(env.unwrapped._feasible.float().mean())
        env.close()
        queue.put(
            {
                "num_envs": num_envs,
                "env_steps_per_s": round(num_envs * steps / wall, 2),
                "make_reset_s": round(make_s, 1),
                "feasible_last_step": round(feasible, 3),
                "torch_peak_gpu_mem_mb": round(torch.cuda.max_memory_allocated() / 2**20, 1),
                "device_used_mem_mb": round(
                    (torch.cuda.mem_get_info()[1] - torch.cuda.mem_get_info()[0]) / 2**20, 1
                ),
            }
        )
    except Exception as e:  # reported in the JSON, the other sizes still run
        queue.put({"num_envs": num_envs, "error": f"{type(e).__name__}: {e}"})


def sac_updates(gradient_steps: int = 50, batch_size: int = 256) -> dict:
    """Time SAC gradient steps on CUDA on a replay buffer of random NBV observations."""
    import numpy as np
    from stable_baselines3.common.logger import configure

    from mem_maniskill.rl.policy import untrained_sac

    model = untrained_sac(2000, batch_size=batch_size, device="cuda")
    model.set_logger(configure(None, []))
    space = model.observation_space
    for _ in range(1000):
        o = {k: v[None] for k, v in space.sample().items()}
        model.replay_buffer.add(o, o, np.zeros((1, 6), "float32"), np.zeros(1), np.zeros(1), [{}])
    model.train(gradient_steps=2, batch_size=batch_size)
    torch.cuda.synchronize()
    t = time.perf_counter()
    model.train(gradient_steps=gradient_steps, batch_size=batch_size)
    torch.cuda.synchronize()
    ms = (time.perf_counter() - t) / gradient_steps * 1000
    return {
        "gradient_steps": gradient_steps,
        "batch_size": batch_size,
        "ms_per_update": round(ms, 2),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 64, 256])
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--timeout", type=float, default=100.0, help="seconds per size")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if not torch.cuda.is_available():
        print(json.dumps({"cuda": False, "message": "no CUDA: the GPU check was skipped"}))
        return 0
    result: dict = {"cuda": True, "device": torch.cuda.get_device_name(0), "sizes": []}
    ctx = mp.get_context("spawn")
    for n in args.sizes:
        queue = ctx.Queue()
        proc = ctx.Process(target=_env_rate, args=(n, args.steps, queue))
        proc.start()
        proc.join(args.timeout)
        if proc.is_alive():
            proc.kill()
            result["sizes"].append({"num_envs": n, "error": f"timeout after {args.timeout} s"})
        else:
            result["sizes"].append(queue.get() if not queue.empty() else {"num_envs": n})
        print(json.dumps(result["sizes"][-1]), flush=True)
    ok = [r for r in result["sizes"] if "env_steps_per_s" in r]
    base = next((r["env_steps_per_s"] for r in ok if r["num_envs"] == 1), None)
    for r in ok:
        if base:
            r["scaling_efficiency"] = round(r["env_steps_per_s"] / (base * r["num_envs"]), 3)
    try:
        result["sac"] = sac_updates()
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
