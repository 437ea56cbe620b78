"""`mem bench sac`: the NBV agent's SAC update, its stages and its references in one run.

Three agents with the same initial networks update on the same replay buffer of NBV
observations (the coarse grid's maps, random values: a conv's cost does not depend on
them), in alternating rounds:
- `sb3_contiguous`: Stable-Baselines3's `SAC.train` with the extractor's conv weights in
  the default layout and its activations out of place, the update as SB3 and a plain
  PyTorch extractor would run it (the reference);
- `sb3`: the same update with the extractor as it is (channels-last, in-place activations);
- `nbv`: `NBVSAC.train` (channels-last, the critics' extractor outside the actor's backward).
The table gives `nbv`'s stages (`SAC_STAGES`, timed by `StageClock`);
`max_parameter_difference` is the largest between `nbv` and `sb3` after updates on the same
batches and noise (0: the cut discards only gradients nobody reads), and between `sb3` and
`sb3_contiguous` (the layouts' float rounding, which Adam's normalised step can make up to
the learning rate per update on a parameter whose gradient is near 0).
"""

from __future__ import annotations

import time

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from mem_maniskill.eval.bench import StageClock, sync_device
from mem_maniskill.rl.policy import untrained_sac
from mem_maniskill.rl.sac import NBVSAC

SAC_STAGES = (
    "replay sample",
    "actor forward",
    "entropy step",
    "TD target",
    "critic step",
    "actor step",
)
"""What an `NBVSAC` update spends its time on; the rest (Polyak averaging, logging) is 'other'.
'actor forward' is the actor on s (with gradient) and on s' (in the TD target, not counted
there)."""

VARIANTS = ("sb3_contiguous", "sb3", "nbv")


def _agent(variant: str, transitions: int, batch_size: int, device: str) -> NBVSAC:
    """An untrained NBV agent (seed 0: the same networks for every variant) whose replay
    buffer holds `transitions` random transitions (seed 0: the same for every variant)."""
    agent = untrained_sac(transitions, seed=0, batch_size=batch_size, device=device)
    agent.set_logger(configure(None, []))
    if variant == "sb3_contiguous":
        for net in (agent.actor, agent.critic, agent.critic_target):
            net.features_extractor.to(memory_format=torch.contiguous_format)
            for m in net.features_extractor.modules():
                if isinstance(m, torch.nn.LeakyReLU):
                    m.inplace = False
    space, rng = agent.observation_space, np.random.default_rng(0)
    space.seed(0)
    for _ in range(transitions):
        obs, next_obs = ({k: v[None] for k, v in space.sample().items()} for _ in range(2))
        action = rng.uniform(-1, 1, (1, 6)).astype(np.float32)
        agent.replay_buffer.add(obs, next_obs, action, rng.normal(size=1), np.zeros(1), [{}])
    agent._current_progress_remaining = 1.0
    return agent


def _update(agent: NBVSAC, variant: str, steps: int, seed: int) -> None:
    """`steps` updates of `agent` by its variant's `train`, batches and noise from `seed`."""
    np.random.seed(seed)  # SB3's replay buffer samples from numpy's global stream
    torch.manual_seed(seed)
    train = NBVSAC.train if variant == "nbv" else SAC.train
    train(agent, gradient_steps=steps, batch_size=agent.batch_size)


def _timed(agent: NBVSAC, variant: str, steps: int, seed: int, device: str) -> float:
    sync_device(device)
    t = time.perf_counter()
    _update(agent, variant, steps, seed)
    sync_device(device)
    return time.perf_counter() - t


def update_stages(agent: NBVSAC, steps: int, seed: int, device: str) -> dict[str, float]:
    """Milliseconds per `NBVSAC` update of each of `SAC_STAGES` and 'other'."""
    sync = torch.cuda.synchronize if device.startswith("cuda") else None
    clock = StageClock(SAC_STAGES, sync)
    clock.wrap(agent.replay_buffer, "sample", "replay sample")
    clock.wrap(agent.actor, "action_log_prob", "actor forward")
    for name, stage in (
        ("_entropy_step", "entropy step"),
        ("_td_target", "TD target"),
        ("_critic_step", "critic step"),
        ("_actor_step", "actor step"),
    ):
        clock.wrap(agent, name, stage)
    try:
        total = _timed(agent, "nbv", steps, seed, device)
    finally:
        clock.unwrap()
    ms = {k: v / steps * 1000 for k, v in clock.seconds.items()}
    return ms | {"other": total / steps * 1000 - sum(ms.values())}


def max_parameter_difference(a: NBVSAC, b: NBVSAC) -> float:
    """The largest absolute difference between the two agents' parameters."""
    diffs = [
        (p - q).abs().max().item()
        for p, q in zip(a.policy.parameters(), b.policy.parameters(), strict=True)
    ]
    return max(diffs + [abs(a.log_ent_coef.item() - b.log_ent_coef.item())])


ROUND = 5
"""Updates per timing round; the variants take turns round by round."""
EQUIVALENCE_UPDATES = 2
"""Updates on the same batches and noise before the parameters are compared (and warm-up)."""


def bench_sac(
    updates: int = 10,
    device: str = "cpu",
    threads: int | None = None,
    seed: int = 3,
    batch_size: int = 256,
) -> dict:
    """Ms per update of the three variants (`VARIANTS`) over `updates` updates each (rounds
    of `ROUND`, alternating) with `batch_size` (the paper's 256) on `device`; `nbv`'s stage table;
    the ratios to the reference; how far `nbv` is from `sb3` (the cut) and `sb3` from
    `sb3_contiguous` (the layout) after the same `EQUIVALENCE_UPDATES` updates."""
    if threads is not None:
        torch.set_num_threads(threads)
    agents = {v: _agent(v, max(1000, batch_size), batch_size, device) for v in VARIANTS}
    for v, agent in agents.items():  # warm-up, and the same batches for the equivalence
        _update(agent, v, EQUIVALENCE_UPDATES, seed)
    cut = max_parameter_difference(agents["sb3"], agents["nbv"])
    layout = max_parameter_difference(agents["sb3_contiguous"], agents["sb3"])
    rounds = max(1, updates // ROUND)
    seconds = dict.fromkeys(VARIANTS, 0.0)
    for r in range(rounds):
        for v in VARIANTS if r % 2 == 0 else VARIANTS[::-1]:
            seconds[v] += _timed(agents[v], v, ROUND, seed + 1 + r, device)
    ms = {v: s / (rounds * ROUND) * 1000 for v, s in seconds.items()}
    stages = update_stages(agents["nbv"], ROUND, seed, device)
    out = {
        "updates_per_variant": rounds * ROUND,
        "batch_size": batch_size,
        "device": device,
        "threads": torch.get_num_threads(),
        "ms_per_update": {v: round(m, 1) for v, m in ms.items()},
        "updates_per_s": {v: round(1000 / m, 2) for v, m in ms.items()},
        "ratio_vs_sb3_contiguous": {v: round(ms["sb3_contiguous"] / m, 3) for v, m in ms.items()},
        "max_parameter_difference": {"nbv_vs_sb3": cut, "sb3_vs_sb3_contiguous": layout},
        "stage_ms": {k: round(v, 1) for k, v in stages.items()},
    }
    print(sac_table(out), flush=True)
    return out


def sac_table(out: dict) -> str:
    """`bench_sac`'s result as text: the stages of an `NBVSAC` update and the three variants."""
    total = sum(out["stage_ms"].values())
    lines = [
        f"SAC update (NBV agent, batch {out['batch_size']}) on {out['device']}, "
        f"{out['threads']} torch thread(s), {out['updates_per_variant']} updates a variant",
        f"{'stage':<16}{'ms/update':>10}{'share':>8}",
    ]
    for name, ms in [*out["stage_ms"].items(), ("total", total)]:
        lines.append(f"{name:<16}{ms:>10.1f}{ms / total:>8.1%}")
    lines.append(f"{'variant':<16}{'ms/update':>10}{'speed-up':>10}  (same run)")
    for v in VARIANTS:
        ms, ratio = out["ms_per_update"][v], out["ratio_vs_sb3_contiguous"][v]
        lines.append(f"{v:<16}{ms:>10.1f}{ratio:>9.2f}x")
    diff = out["max_parameter_difference"]
    lines.append(
        f"largest parameter difference after 2 updates: nbv vs sb3 {diff['nbv_vs_sb3']:.1e}, "
        f"sb3 vs sb3_contiguous {diff['sb3_vs_sb3_contiguous']:.1e}"
    )
    return "\n".join(lines)
