"""The NBV agent's SAC update: the same parameters as Stable-Baselines3's after the same
batches, in less time, and `mem bench sac`'s stages and references."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from mem_maniskill.eval.bench_sac import (
    EQUIVALENCE_UPDATES,
    SAC_STAGES,
    VARIANTS,
    _agent,
    _update,
    bench_sac,
    max_parameter_difference,
    sac_table,
)
from mem_maniskill.rl.sac import NBVSAC


@pytest.fixture(scope="module")
def agents() -> dict[str, NBVSAC]:
    return {v: _agent(v, 64, 16, "cpu") for v in VARIANTS}


def test_update_is_sb3s_update(agents):
    """Two updates on the same batches and noise: `NBVSAC.train` leaves every parameter and
    the entropy coefficient exactly where SB3's `SAC.train` leaves them, logs the same
    scalars, and the update moved them."""
    start = [p.detach().clone() for p in agents["nbv"].policy.parameters()]
    for v in ("sb3", "nbv"):
        _update(agents[v], v, 2, seed=7)
    assert max_parameter_difference(agents["sb3"], agents["nbv"]) == 0.0
    moved = max(
        (p - q).abs().max().item() for p, q in zip(agents["nbv"].policy.parameters(), start)
    )
    assert moved > 1e-4
    logged = [agents[v].logger.name_to_value for v in ("sb3", "nbv")]
    assert set(logged[0]) == set(logged[1]) >= {"train/actor_loss", "train/critic_loss"}
    for key in logged[0]:
        assert logged[1][key] == pytest.approx(logged[0][key], rel=1e-6), key
    assert agents["nbv"]._n_updates == agents["sb3"]._n_updates == 2


def test_channels_last_layout_changes_features_by_rounding_only(agents):
    """The extractor's conv weights are channels-last (and so are the convs' outputs); in the
    default layout the features are the same to float rounding."""
    agent = agents["sb3"]
    extractor = copy.deepcopy(agent.actor.features_extractor)
    conv = extractor.enriched[0]
    assert conv.weight.is_contiguous(memory_format=torch.channels_last)
    assert not conv.weight.is_contiguous()
    obs = agent.replay_buffer.sample(8).observations
    obs = {k: v.float() / 255 if v.dtype == torch.uint8 else v for k, v in obs.items()}
    with torch.no_grad():
        assert conv(obs["enriched"]).is_contiguous(memory_format=torch.channels_last)
        channels_last = extractor(obs)
        extractor.to(memory_format=torch.contiguous_format)
        assert conv.weight.is_contiguous()
        contiguous = extractor(obs)
    assert torch.allclose(contiguous, channels_last, atol=1e-5)
    assert contiguous.abs().max() > 1e-3


def test_bench_sac_prints_stages_and_ratios(capsys):
    """A small `mem bench sac` (batch 32): the named stages hold nearly all of the update
    (what none of them timed is 'other'), each variant has a time and a ratio, and the cut
    leaves the parameters equal."""
    out = bench_sac(updates=5, batch_size=32, seed=1)
    stages = out["stage_ms"]
    assert set(stages) == set(SAC_STAGES) | {"other"}
    assert all(stages[s] > 0 for s in ("actor forward", "critic step", "actor step"))
    assert -1.0 < stages["other"] < 0.2 * sum(stages.values())  # measured 1.5-2.5 %
    assert set(out["ms_per_update"]) == set(VARIANTS)
    assert out["ratio_vs_sb3_contiguous"]["sb3_contiguous"] == 1.0
    assert all(np.isfinite(r) and r > 0 for r in out["ratio_vs_sb3_contiguous"].values())
    assert out["max_parameter_difference"]["nbv_vs_sb3"] == 0.0
    # the layouts round differently; Adam's normalised step can turn that into up to
    # lr (3e-4) per step on a parameter whose gradient is near 0, in each of the two agents
    bound = 2 * EQUIVALENCE_UPDATES * 3e-4
    assert out["max_parameter_difference"]["sb3_vs_sb3_contiguous"] < bound
    text = capsys.readouterr().out
    assert text.startswith("SAC update (NBV agent, batch 32)")
    assert sac_table(out) in text and "critic step" in text
