"""Tiny end-to-end run on the coarse grid: generate -> train -> resume -> load -> predict."""

import json
import math
import random
from dataclasses import replace

import pytest
import torch
from truth import share_near

from mem_maniskill.cnabu.checkpoint import TENSOR_KEYS, load_checkpoint, save_checkpoint
from mem_maniskill.cnabu.data import SceneDataset
from mem_maniskill.cnabu.generate import GenerateConfig, generate
from mem_maniskill.cnabu.inference import load_observation_updater
from mem_maniskill.cnabu.train import TrainConfig, train, view_order
from mem_maniskill.envs.pushing import PUSH_MECHANICS
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec


def tiny_config(out, **overrides) -> GenerateConfig:
    """A small real data-generation job: val seeds, one worker, 160x120 frames."""
    base = dict(split="val", out=out, workers=1, max_tries=20, camera_width=160, camera_height=120)
    return GenerateConfig(**{**base, **overrides})


def tiny_train(data, out, **overrides) -> TrainConfig:
    """A small real training job on `data` (also its validation set): one epoch, width 8."""
    base = dict(data=data, val=data, out=out, epochs=1, batch_size=2, width=8, threads=1)
    return TrainConfig(**{**base, **overrides})


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    """Two scenes of three views and two pushes each, each push followed by two views of the
    scene after it: the data of both models' tests."""
    root = tmp_path_factory.mktemp("cnabu")
    cfg = tiny_config(root / "data", scenes=2, views=3, scenes_per_shard=1, pushes=2, post_views=2)
    manifest = generate(cfg)
    return root, cfg, manifest


def test_generate_writes_shards_manifest_and_resumes(tiny_data):
    root, cfg, manifest = tiny_data
    assert manifest["complete"] and manifest["counts"]["scenes"] == 2
    assert manifest["counts"]["views"] == 6 and manifest["seeds"] == [100000, 100001]
    assert manifest["counts"]["post_views"] == 8 and manifest["config"]["post_views"] == 2
    data = SceneDataset(cfg.out)
    r = data.records[0]
    assert r.gt_occupancy.shape == (80, 40, 26) and r.ev_free.shape == (3, 80, 40, 26)
    assert r.gt_occupancy.any() and r.ev_occupied.any() and (r.ev_semantic >= 0).any()
    # Occupied evidence lies on (dilated) ground truth.
    assert share_near(r.ev_occupied, r.gt_occupancy) > 0.95
    # A rerun finds all shards done; a different config is refused.
    mtime = (cfg.out / "shard_00000.h5").stat().st_mtime
    again = generate(cfg)
    assert again["counts"] == manifest["counts"]
    assert (cfg.out / "shard_00000.h5").stat().st_mtime == mtime
    with pytest.raises(ValueError, match="another config"):
        generate(GenerateConfig(**{**cfg.__dict__, "views": 4}))
    with pytest.raises(ValueError, match="post_views=2: must be >= 0, and 0 without pushes"):
        GenerateConfig(pushes=0, post_views=2).validate()


def test_train_resume_load_predict(tiny_data):
    root, cfg, _ = tiny_data
    tcfg = tiny_train(cfg.out, root / "run", sequence=2)
    res = train(tcfg)
    assert len(res["history"]) == 1
    ck = load_checkpoint(root / "run" / "last.pt")
    assert ck["epoch"] == 0 and ck["net"]["width"] == 8
    # Resume state too is tensors and JSON values: the optimizer state, both RNG states.
    plain = torch.load(root / "run" / "last.pt", weights_only=True)
    json.dumps({k: v for k, v in plain.items() if k not in TENSOR_KEYS})
    assert set(TENSOR_KEYS) <= set(plain) and isinstance(plain["torch_rng"], torch.Tensor)
    with pytest.raises(ValueError, match="pass --resume"):
        train(tcfg)  # the same --out again, without --resume
    res2 = train(TrainConfig(**{**tcfg.__dict__, "epochs": 2, "resume": True}))
    assert [h["epoch"] for h in res2["history"]] == [1, 2]
    hist = json.loads((root / "run" / "history.json").read_text())
    assert hist[-1]["epoch"] == 2 and "cnabu/occ_miou" in hist[-1]
    upd = load_observation_updater(root / "run" / "best.pt")
    data = SceneDataset(cfg.out)
    belief = Belief.prior(upd.grid, 15)
    for k in range(3):
        belief = upd.update(belief, data.records[0].evidence(k))
    assert float(belief.alpha.min()) >= 1 and float(belief.lam.min()) >= 1
    assert belief.semantic_uncertainty().shape == (1, 80, 40)


def test_view_order_runs_or_revisits():
    rng = random.Random(0)
    run = view_order(rng, 12, 5)
    assert run == list(range(run[0], run[0] + 5)) and 0 <= run[0] <= 7
    long = view_order(rng, 4, 10)  # more steps than views: permutations, one after another
    assert len(long) == 10 and sorted(long[:4]) == sorted(long[4:8]) == [0, 1, 2, 3]
    assert set(long[8:]) <= {0, 1, 2, 3} and len(set(long[8:])) == 2
    with pytest.raises(ValueError, match="num_views=0"):
        view_order(rng, 0, 3)


def test_fine_tune_from_init_on_long_sequences(tiny_data, tiny_checkpoint):
    root, cfg, _ = tiny_data
    # sequences longer than the stored views revisit them; starts from the given weights
    tuned = tiny_train(
        cfg.out, root / "tuned", sequence=3 * cfg.views, init=tiny_checkpoint, anneal_epochs=0
    )
    res = train(tuned)
    assert len(res["history"]) == 1 and math.isfinite(res["history"][0]["train_loss"])
    assert res["history"][0]["kl"] == tuned.kl_weight  # no ramp
    start = load_checkpoint(tiny_checkpoint)["model"]
    after = load_checkpoint(root / "tuned" / "last.pt")["model"]
    # AdamW moves every weight by about lr per step from where it started: near, not equal
    key = next(k for k, v in start.items() if v.is_floating_point() and v.numel() > 100)
    diff = (after[key].float() - start[key].float()).abs()
    assert 0 < float(diff.max()) < 0.2
    with pytest.raises(ValueError, match="width"):
        train(tiny_train(cfg.out, root / "bad", width=16, init=tiny_checkpoint))
    with pytest.raises(ValueError, match="select='loss': allowed 'val_loss', 'sem_miou', 'gain'"):
        TrainConfig(select="loss").validate()
    with pytest.raises(ValueError, match="select='gain': only for model='push'"):
        TrainConfig(select="gain").validate()
    with pytest.raises(ValueError, match="push_base='none': allowed 'rigid', 'prior'"):
        TrainConfig(push_base="none").validate()


def test_selection_by_gain_ranks_the_lesser_gain_over_the_better_baseline():
    from mem_maniskill.cnabu.train import _selection_score

    m = {"rigid/occ_miou": 0.69, "prior/occ_miou": 0.66, "rigid/sem_miou": 0.43}
    m |= {"prior/sem_miou": 0.41, "push_model/occ_miou": 0.70, "push_model/sem_miou": 0.45}
    # occ +0.01 over rigid, sem +0.02 over rigid: the lesser, negated (lower is better)
    assert _selection_score("gain", 2.0, m, "push_model") == pytest.approx(-0.01)
    m["prior/sem_miou"] = 0.46  # the prior is the better baseline now: sem -0.01
    assert _selection_score("gain", 2.0, m, "push_model") == pytest.approx(0.01)
    assert _selection_score("sem_miou", 2.0, m, "push_model") == pytest.approx(-0.45)
    assert _selection_score("val_loss", 2.0, m, "push_model") == 2.0


@pytest.fixture(scope="module")
def tiny_checkpoint(tiny_data):
    root, cfg, _ = tiny_data
    out = root / "ck"
    train(tiny_train(cfg.out, out, sequence=2))
    return out / "best.pt"


def test_checkpoint_and_dataset_errors(tiny_data, tiny_checkpoint, tmp_path):
    root, cfg, _ = tiny_data
    with pytest.raises(FileNotFoundError, match="train-cnabu"):
        load_observation_updater(tmp_path / "missing.pt")
    (tmp_path / "corrupt.pt").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="not a readable CNABU checkpoint"):
        load_observation_updater(tmp_path / "corrupt.pt")
    other = GridSpec.preset("paper", (-0.4, 0.7, 0.0))
    with pytest.raises(ValueError, match="grid"):
        load_checkpoint(tiny_checkpoint, grid=other)
    with pytest.raises(ValueError, match="classes"):
        load_checkpoint(tiny_checkpoint, num_classes=7)
    with pytest.raises(ValueError, match="expected 'push'"):
        load_checkpoint(tiny_checkpoint, kind="push")
    with pytest.raises(FileNotFoundError, match="mem generate"):
        SceneDataset(tmp_path)
    # A header value that is not plain JSON would need unpickling: never written.
    model = load_observation_updater(tiny_checkpoint).model
    with pytest.raises(ValueError, match="header is not plain JSON"):
        save_checkpoint(tmp_path / "x.pt", "obs", model, other, {"data": tmp_path})
    assert not (tmp_path / "x.pt").exists()
    (cfg.out / "shard_00001.h5").rename(tmp_path / "moved.h5")
    try:
        with pytest.raises(ValueError, match="HDF5"):
            (cfg.out / "shard_00001.h5").write_bytes(b"junk")
            SceneDataset(cfg.out)
    finally:
        (tmp_path / "moved.h5").rename(cfg.out / "shard_00001.h5")


def test_push_data_train_predict(tiny_data, tmp_path):
    from mem_maniskill.cnabu.inference import load_push_predictor

    _, cfg, manifest = tiny_data
    rec = SceneDataset(cfg.out).records[0]
    assert manifest["config"]["pushes"] == 2 and manifest["counts"]["pushes"] == 4
    assert manifest["config"]["push_mechanics"] == PUSH_MECHANICS
    assert len(rec.pushes) == 2
    first, p = rec.pushes
    assert p.gt_occupancy_after.shape == rec.gt_occupancy.shape
    assert first.swept.start != p.swept.start  # two different pushes
    changed = []
    for q in rec.pushes:
        assert float(q.displacement.max()) > 0.005  # something moved
        changed.append((q.gt_occupancy_after != rec.gt_occupancy).any(-1))
        assert changed[-1].any()
    # Both start from the state after the views: the second push's scene does not carry
    # what the first one moved.
    assert (changed[0] & ~changed[1]).sum() > 10
    with pytest.raises(ValueError, match="another config"):
        generate(GenerateConfig(**{**cfg.__dict__, "pushes": 3}))
    res = train(
        tiny_train(
            cfg.out,
            tmp_path / "run",
            model="push",
            epochs=2,
            batch_size=1,
            select="sem_miou",
            patience=5,
        )
    )
    hist = res["history"]
    assert {"push_model/sem_miou", "rigid/sem_miou", "prior/sem_miou"} <= set(hist[0])
    # The best checkpoint is the epoch of the highest validation semantic mIoU.
    assert res["best_val"] == pytest.approx(-max(h["push_model/sem_miou"] for h in hist))
    predictor = load_push_predictor(tmp_path / "run" / "best.pt")
    assert predictor.model.cfg.base == "rigid"  # the default push_base
    pred, p_changed = predictor.predict(
        Belief.prior(GridSpec.from_dict(manifest["grid"]), 15), p.swept
    )
    assert p_changed.shape == (1, 80, 40) and float(pred.beta.min()) >= 1
    with pytest.raises(ValueError, match="'push' checkpoint, expected 'obs'"):
        load_observation_updater(tmp_path / "run" / "best.pt")


def test_views_after_a_push_see_the_scene_after_it(tiny_data):
    _, cfg, _ = tiny_data
    rec = SceneDataset(cfg.out).records[0]
    for p in rec.pushes:
        assert p.num_views_after == 2 and p.views_after.actions.shape == (2, 6)
        after = share_near(p.views_after.occupied, p.gt_occupancy_after)
        before = share_near(p.views_after.occupied, rec.gt_occupancy)
        assert after > 0.95 and after > before  # they see the moved scene


def test_obs_training_runs_sequences_across_a_push(tiny_data, tmp_path):
    from mem_maniskill.cnabu.train import ObsTask

    _, cfg, _ = tiny_data
    data = SceneDataset(cfg.out)
    tcfg = tiny_train(cfg.out, tmp_path / "run", sequence=5, push_sequences=1.0)
    task = ObsTask(tcfg, data, data)
    assert task.predictor is not None  # the shipped push model carries sequences across
    plan = task._plan(data.records, random.Random(0))
    assert plan.pushes is not None and plan.length == 5
    assert 1 <= len(plan.before[0]) <= 3 and len(plan.after[0]) == 5 - len(plan.before[0])
    assert all(max(o) < 2 for o in plan.after)  # indices of the two views after the push
    val = task._plan(data.records, None)  # validation: all views, the first push, all after
    assert val.pushes == [0, 0] and val.length == 3 + 2
    res = train(tcfg)
    row = res["history"][0]
    assert math.isfinite(row["train_loss"]) and math.isfinite(row["val_loss"])
    assert {"after_push/sem_miou", "after_push_views/sem_miou"} <= set(row)
    forgetting = ObsTask(replace(tcfg, post_push_forget=0.3), data, data)
    rec = data.records[0]
    updater, b = load_observation_updater(), Belief.prior(data.grid, 15)
    for k in range(rec.num_views):
        b = updater.update(b, rec.evidence(k))
    carried = task._push(b, [rec.pushes[0]]), forgetting._push(b, [rec.pushes[0]])
    # the columns the push changed are back at the prior: less evidence than predicted
    evidence = [float((c.alpha + c.beta).sum()) for c in carried]
    assert evidence[1] < evidence[0]
    with pytest.raises(ValueError, match="post_push_forget=1.0: allowed"):
        TrainConfig(post_push_forget=1.0).validate()
    with pytest.raises(ValueError, match="push_sequences=1.5: allowed 0..1"):
        TrainConfig(push_sequences=1.5).validate()
