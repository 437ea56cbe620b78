"""`mem record-sequences`: the planners' episodes stored as observation-CNABU training data."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from truth import share_near

from mem_maniskill.cnabu.data import SceneDataset
from mem_maniskill.cnabu.train import TrainConfig, train
from mem_maniskill.eval.sequences import RecordSequencesConfig, record_sequences
from mem_maniskill.planning.loop import EpisodeConfig


def test_episodes_become_sequences_that_train_and_resume(tmp_path):
    cfg = RecordSequencesConfig(
        out=tmp_path / "seq",
        split="val",
        scenes=1,
        hard_scenes=False,
        methods=("random-view",),
        budget=12,
        episode=EpisodeConfig(camera_width=160, camera_height=120),
    )
    manifest = record_sequences(cfg)
    assert manifest["complete"] and manifest["counts"]["scenes"] == 1
    data = SceneDataset(cfg.out)
    r = data.records[0]
    # One frame per feasible view of the 12 steps, in order, of this scene's objects.
    assert 10 < r.num_views <= 12 and r.ev_occupied.shape == (r.num_views, *data.grid.shape)
    assert r.actions.shape == (r.num_views, 6)
    assert share_near(r.ev_occupied, r.gt_occupancy) > 0.95
    # A rerun finds the episode done and records nothing; other settings are refused.
    shard = cfg.out / manifest["shards"][0]
    mtime = shard.stat().st_mtime_ns
    assert record_sequences(cfg)["counts"] == manifest["counts"]
    assert shard.stat().st_mtime_ns == mtime
    with pytest.raises(ValueError, match="other settings"):
        record_sequences(replace(cfg, budget=11))
    # The observation CNABU trains on them as on `mem generate`'s data.
    res = train(
        TrainConfig(
            model="obs",
            data=cfg.out,
            val=cfg.out,
            out=tmp_path / "run",
            epochs=1,
            batch_size=1,
            width=8,
            threads=1,
            sequence=r.num_views,
        )
    )
    hist = res["history"][0]
    assert math.isfinite(hist["train_loss"])
    # Validated after 10 updates and after the whole episode, where a drift would show.
    assert 0 < hist["cnabu/sem_miou"] <= 1 and 0 < hist["cnabu_all/sem_miou"] <= 1


def test_pushing_methods_and_bad_settings_are_refused():
    with pytest.raises(ValueError, match="'pomdp-cnabu-informed' pushes; only view-only"):
        RecordSequencesConfig(methods=("pomdp-cnabu-informed",)).validate()
    with pytest.raises(ValueError, match="scenes=0"):
        RecordSequencesConfig(scenes=0).validate()
    with pytest.raises(ValueError, match="budget=0"):
        RecordSequencesConfig(budget=0).validate()
