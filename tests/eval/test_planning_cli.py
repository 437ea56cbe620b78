"""`mem run` and `mem eval-planning`: the files and keys scripts read."""

import json

import pytest

from mem_maniskill.cli import main
from mem_maniskill.eval.planning_eval import EvalPlanningConfig, evaluate, paired_differences
from mem_maniskill.planning.loop import EpisodeConfig

SMALL = ["--episode.camera-width", "160", "--episode.camera-height", "120"]
STEP_KEYS = {
    "step", "kind", "vig_nbv", "vig_push", "occ_miou", "sem_miou", "sem_miou_gt", "displacement_m",
    "events",
    "view_selection_s", "push_selection_s", "iteration_s",
}  # fmt: skip
SUMMARY_KEYS = {
    "final_occ_miou", "final_sem_miou", "final_sem_miou_gt", "displacement_m", "num_pushes",
    "collision",
    "view_selection_s", "push_selection_s", "iteration_s",
}  # fmt: skip


def test_run_writes_steps_summary_and_video(tmp_path, capsys):
    out = tmp_path / "ep"
    args = ["run", "--method", "pomdp-cnabu-informed", "--seed", "200003", "--budget", "3"]
    main(args + ["--out", str(out), "--episode.selector.delta-view", "1e-6", *SMALL])
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    lines = [json.loads(x) for x in (out / "steps.jsonl").read_text().splitlines()]
    assert len(lines) == 3 and all(STEP_KEYS <= set(s) for s in lines)
    assert lines[0]["kind"] == "view" and "position" in lines[0] and "target" in lines[0]
    assert lines[1]["kind"] == "push"  # with a tiny Delta_view, any feasible push wins
    assert set(lines[1]["push"]) == {"start", "direction", "length"}
    assert lines[2]["kind"] == "view"  # no push on the budget's last action
    assert (out / "push_stages_002.png").stat().st_size > 5000
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["final_sem_miou"] == lines[-1]["sem_miou"] == printed["final_sem_miou"]
    # dropping classes the scene lacks (IoU 0) from the mean can only raise it
    assert all(s["sem_miou_gt"] >= s["sem_miou"] for s in lines)
    assert summary["config"]["episode"]["selector"]["delta_view"] == 1e-6
    assert (out / "rollout.mp4").stat().st_size > 10_000


def test_run_rejects_an_unknown_method(tmp_path):
    with pytest.raises(ValueError, match="method='nbv': allowed random-view, pomdp-cnabu-view"):
        main(["run", "--method", "nbv", "--out", str(tmp_path)])


def test_eval_planning_aggregates_and_resumes(tmp_path):
    cfg = EvalPlanningConfig(
        methods=("random-view",),
        seeds="200001,200002",
        budget=2,
        out=tmp_path,
        workers=1,
        episode=EpisodeConfig(camera_width=160, camera_height=120),
    )
    result = evaluate(cfg)
    row = result["methods"]["random-view"]
    assert row["episodes"] == 2 and row["seeds"] == [200001, 200002]
    mean, std = row["final_sem_miou"]
    assert 0.05 < mean <= 1 and std >= 0
    assert row["final_sem_miou_gt"][0] >= mean
    assert row["num_pushes"] == [0.0, 0.0] and row["collision_pct"] == 0.0
    assert "| random-view |" in (tmp_path / "results.md").read_text()
    hidden = result["hidden_fraction"]
    assert set(hidden) == {"200001", "200002"} and all(0.0 < h < 0.8 for h in hidden.values())
    assert result["occlusion_heavy_seeds"] and "random-view" in result["occlusion_heavy"]
    assert set(result["per_scene"]["random-view"]) == {"200001", "200002"}
    assert result["paired"] == {"all": {}, "occlusion_heavy": {}}  # no pushing method
    assert (tmp_path / "miou_curves.png").stat().st_size > 5000
    summary = tmp_path / "random-view" / "200001" / "summary.json"
    stamp = summary.stat().st_mtime_ns
    assert evaluate(cfg) == result  # finished episodes are not run again
    assert summary.stat().st_mtime_ns == stamp
    with pytest.raises(ValueError, match="method='x'"):
        evaluate(EvalPlanningConfig(methods=("x",), out=tmp_path))


def test_suite_yaml_sets_methods_seeds_budget(tmp_path):
    cfg = EvalPlanningConfig(suite="tasks/planning_eval.yaml")
    cfg.apply_suite()
    assert cfg.budget == 40 and "pomdp-cnabu-informed" in cfg.methods
    bad = tmp_path / "bad.yaml"
    bad.write_text("budget: 3\nsteps: 4\n")
    with pytest.raises(ValueError, match=r"unknown keys \['steps'\]"):
        EvalPlanningConfig(suite=bad).apply_suite()
    with pytest.raises(ValueError, match="budget: given both as a flag and in the suite"):
        EvalPlanningConfig(suite="tasks/planning_eval.yaml", budget=5).apply_suite()


def test_paired_differences_per_scene():
    def scene(occ, sem):
        return {"final_occ_miou": occ, "final_sem_miou": sem}

    per_scene = {
        "pomdp-cnabu-view": {"1": scene(0.8, 0.6), "2": scene(0.9, 0.7), "3": scene(0.7, 0.5)},
        "pomdp-cnabu-informed": {"1": scene(0.8, 0.6), "2": scene(0.85, 0.8)},
        "random-view": {"1": scene(0.6, 0.4)},
    }
    methods = ("random-view", "pomdp-cnabu-view", "pomdp-cnabu-informed")
    pairs = paired_differences(per_scene, methods, [1, 2, 3])
    assert set(pairs) == {
        "pomdp-cnabu-informed - random-view",
        "pomdp-cnabu-informed - pomdp-cnabu-view",
    }
    row = pairs["pomdp-cnabu-informed - pomdp-cnabu-view"]
    assert row["scenes"] == 2  # scene 3 has no informed episode
    assert row["final_sem_miou"]["diff"] == pytest.approx([0.05, 0.05])
    assert (row["final_sem_miou"]["better"], row["final_sem_miou"]["worse"]) == (1, 0)
    assert (row["final_occ_miou"]["better"], row["final_occ_miou"]["worse"]) == (0, 1)
    assert pairs["pomdp-cnabu-informed - random-view"]["final_occ_miou"]["diff"][
        0
    ] == pytest.approx(0.2)
