"""Benchmark suites: the shipped suite files and every check that runs before any episode."""

import json
from dataclasses import replace

import pytest

from mem_maniskill.eval.belief_eval import parse_seeds
from mem_maniskill.eval.hardness import hard_seeds
from mem_maniskill.eval.planning_eval import EvalPlanningConfig, evaluate
from mem_maniskill.eval.report import paper_values
from mem_maniskill.eval.reveal_eval import EvalRevealConfig
from mem_maniskill.eval.suite import (
    EpisodeKey,
    Suite,
    check_folder,
    config_difference,
    folder_suite,
    pending_episodes,
    upgrade_recorded,
)
from mem_maniskill.fileio import config_json
from mem_maniskill.planning.loop import METHODS, EpisodeConfig, episode_seed

PAPER_ROWS = {
    "rl-cnabu-view", "rl-cnabu-view-privileged", "pomdp-cnabu-view", "random-view",
    "rl-cnabu-push", "pomdp-cnabu-push", "pomdp-cnabu-push-tof", "pomdp-cnabu-informed",
    "pomdp-cnabu-informed-uo",
}  # fmt: skip


def test_shipped_suites():
    paper = EvalPlanningConfig(suite="tasks/benchmark/paper.yaml").resolve()
    assert (paper.name, paper.trials, paper.budget, paper.hard_scenes) == ("paper", 3, 40, True)
    assert set(paper.methods) == set(METHODS)  # every method row of the registry
    assert paper.episode.completion == 0.99 and paper.episode.informed.k == (2.0, 3.0, 4.0, 5.0)
    quick = EvalPlanningConfig(suite="tasks/benchmark/quick.yaml").resolve()
    assert quick.methods == (
        "random-view", "pomdp-cnabu-view", "pomdp-cnabu-push", "pomdp-cnabu-informed",
    )  # fmt: skip
    assert (len(quick.seeds), quick.trials, quick.budget) == (6, 1, 20)
    assert len(quick.episodes()) == 24 and len(paper.episodes()) == 3 * 25 * len(paper.methods)


def test_paper_values_transcribe_tables_one_and_two():
    rows = paper_values()
    assert set(rows) == PAPER_ROWS and set(METHODS) <= PAPER_ROWS
    assert rows["pomdp-cnabu-push"].sem_miou == [0.720, 0.019]
    assert rows["pomdp-cnabu-push"].iteration_s == [40.093, 10.095]  # Table I
    assert rows["rl-cnabu-push"].view_selection_s == [0.022, 0.001]
    assert rows["pomdp-cnabu-informed-uo"].collision_pct == 9.33
    assert rows["random-view"].mad_m is None  # "-" in Table II


def test_suite_flags_and_yaml_do_not_mix(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("budget: 3\nsteps: 4\n")
    with pytest.raises(ValueError, match=r"unknown keys \['steps'\]"):
        EvalPlanningConfig(suite=bad).resolve()
    with pytest.raises(ValueError, match="budget: given both as a flag and in the suite"):
        EvalPlanningConfig(suite="tasks/benchmark/quick.yaml", budget=5).resolve()
    paper = "tasks/benchmark/paper.yaml"
    with pytest.raises(ValueError, match="episode.completion: given both"):
        EvalPlanningConfig(suite=paper, episode=EpisodeConfig(completion=0.9)).resolve()
    # a flag the suite leaves alone is kept
    suite = EvalPlanningConfig(suite=paper, episode=EpisodeConfig(camera_width=160)).resolve()
    assert suite.episode.camera_width == 160 and suite.episode.completion == 0.99


def test_bad_input_is_refused_before_any_episode(tmp_path, monkeypatch):
    suite = tmp_path / "s.yaml"
    suite.write_text("methods: [random-view, nbv]\nseeds: [200001]\n")
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="method='nbv': allowed random-view, pomdp-cnabu-view"):
        evaluate(EvalPlanningConfig(suite=suite, out=out))
    cfg = EvalPlanningConfig(methods=("random-view",), seeds="200001", out=out)
    # One connection attempt of about a second instead of Ray's default twenty.
    monkeypatch.setenv("RAY_gcs_server_port_wait_time_s", "1")
    with pytest.raises(ValueError, match="ray='10.255.255.1:6379': no Ray cluster reachable"):
        evaluate(replace(cfg, ray="10.255.255.1:6379"))
    assert not out.exists()  # nothing written, no episode run
    with pytest.raises(ValueError, match="trials=0"):
        evaluate(replace(cfg, trials=0))


def _finished(out, key: EpisodeKey, config: dict) -> None:
    key.folder(out).mkdir(parents=True)
    (key.folder(out) / "summary.json").write_text(json.dumps({"config": config}))


def test_results_folder_of_another_suite_or_config(tmp_path):
    suite = Suite("quick", ("random-view",), [200001, 200002], trials=1, budget=2)
    key = EpisodeKey("random-view", 200001, 0)
    _finished(tmp_path, key, suite.episode_config(key))
    with pytest.raises(ValueError, match="episodes without a suite.json"):
        check_folder(tmp_path, suite)
    (tmp_path / "suite.json").write_text(json.dumps(suite.to_json()))
    check_folder(tmp_path, suite)
    with pytest.raises(ValueError, match="holds results of suite 'quick', this is suite 'paper'"):
        check_folder(tmp_path, Suite("paper", suite.methods, suite.seeds))
    assert pending_episodes(tmp_path, suite) == [EpisodeKey("random-view", 200002, 0)]
    longer = Suite("quick", suite.methods, suite.seeds, trials=1, budget=3)
    with pytest.raises(ValueError, match=r"random-view/200001/0 \(budget: 2 recorded, 3 now\)"):
        pending_episodes(tmp_path, longer)
    assert len(pending_episodes(tmp_path, longer, rerun_changed=True)) == 2
    small = Suite("quick", suite.methods, suite.seeds, 1, 2, EpisodeConfig(camera_width=160))
    with pytest.raises(ValueError, match="episode.camera_width: 320 recorded, 160 now"):
        pending_episodes(tmp_path, small)


def test_a_folder_that_gains_methods_records_them_all(tmp_path):
    """suite.json of a folder that gained a method lists the earlier ones too (the report
    covers the folder), while a run still runs only the methods it was given."""
    assert folder_suite(tmp_path, Suite("cli", ("random-view",), [200001])).methods == (
        "random-view",
    )
    first = Suite("cli", ("random-view", "pomdp-cnabu-view"), [200001, 200002], trials=1)
    (tmp_path / "suite.json").write_text(json.dumps(first.to_json()))
    later = Suite("cli", ("rl-cnabu-view", "random-view"), [200002, 200003], trials=2)
    merged = folder_suite(tmp_path, later)
    assert merged.methods == ("random-view", "pomdp-cnabu-view", "rl-cnabu-view")
    assert merged.seeds == [200001, 200002, 200003] and merged.trials == 2
    assert {k.method for k in pending_episodes(tmp_path, later)} == set(later.methods)


def test_config_difference_names_the_nested_field():
    a = {"budget": 2, "episode": {"selector": {"delta_view": 2.0}}}
    b = {"budget": 2, "episode": {"selector": {"delta_view": 1.0}}}
    assert config_difference(a, b) == "episode.selector.delta_view: 2.0 recorded, 1.0 now"
    assert config_difference(a, a) is None


def test_push_limits_recorded_by_older_episodes_are_the_push_config():
    """Episodes recorded before the samplers' push limits moved to `PushConfig` still match,
    unless they were run with other limits."""
    now = {"budget": 2, "episode": config_json(EpisodeConfig())}
    old = json.loads(json.dumps(now))
    old["episode"]["random_push"] |= {"min_length": 0.05, "max_length": 0.25, "tool_width": 0.09}
    old["episode"]["informed"] |= {
        "min_length": 0.05,
        "max_length": 0.25,
        "tool_half_extent": [0.045, 0.01],
    }
    assert config_difference(old, now) is not None
    assert config_difference(upgrade_recorded(old), now) is None
    old["episode"]["informed"]["max_length"] = 0.2
    diff = config_difference(upgrade_recorded(old), now)
    assert diff == "episode.informed.max_length: 0.2 recorded, None now"


def test_episode_seed_per_trial():
    assert episode_seed(200001, 0) == 200001  # one-trial runs keep their episodes
    seeds = {episode_seed(s, t) for s in (200001, 200002) for t in range(3)}
    assert len(seeds) == 6
    with pytest.raises(ValueError, match="trial=-1"):
        episode_seed(1, -1)


def test_benchmark_scenes_pass_the_hardness_filter():
    paper = EvalPlanningConfig(suite="tasks/benchmark/paper.yaml").resolve()
    quick = EvalPlanningConfig(suite="tasks/benchmark/quick.yaml").resolve()
    assert list(quick.seeds) == list(paper.seeds[:6]) and len(paper.seeds) == 25
    assert parse_seeds(EvalRevealConfig().seeds) == list(quick.seeds)  # eval-reveal's default
    # The suites' first scene passes the filter live (it alone is not listed), the test
    # split's first one fails it. That they are the first hard test seeds: the slow test.
    with pytest.raises(ValueError, match=r"seeds: 200000 \(\d hidden objects\) fail the hardness"):
        Suite("x", ("random-view",), [paper.seeds[0], 200000], hard_scenes=True).validate()


@pytest.mark.slow  # scans 200000..200192: every scene is built and settled
def test_paper_suite_lists_the_first_25_hard_test_seeds():
    paper = EvalPlanningConfig(suite="tasks/benchmark/paper.yaml").resolve()
    assert hard_seeds("test", 25) == list(paper.seeds)


def test_episode_config_has_no_checkout_path_and_digests_the_rl_policy(tmp_path):
    """A results folder resumes from another checkout: shipped files are recorded by
    digest, never by where this checkout keeps them."""
    suite = Suite("quick", ("rl-cnabu-view", "random-view"), [200001], trials=1, budget=2)
    rl = suite.episode_config(EpisodeKey("rl-cnabu-view", 200001, 0))
    assert rl["episode"]["policy"] is None and rl["episode"]["privileged_policy"] is None
    assert "/assets/" not in json.dumps(rl)
    assert len(rl["weights"]["policy"]) == 16  # the shipped nbv_sac.zip's sha256 prefix
    assert "policy" not in suite.episode_config(EpisodeKey("random-view", 200001, 0))["weights"]
    other = tmp_path / "other.zip"
    other.write_bytes(b"not the shipped policy")
    mine = Suite("quick", suite.methods, suite.seeds, 1, 2, EpisodeConfig(policy=other))
    changed = mine.episode_config(EpisodeKey("rl-cnabu-view", 200001, 0))
    assert config_difference(rl, changed).startswith("episode.policy")
    # Recorded before the default became None: the shipped file's path in some checkout.
    old = {**rl, "episode": {**rl["episode"], "policy": "/old/checkout/assets/weights/nbv_sac.zip"}}
    assert config_difference(upgrade_recorded(old), rl) is None


def test_episodes_recorded_before_the_post_push_settings_ran_with_the_model_prediction():
    now = {"budget": 2, "episode": config_json(EpisodeConfig())}
    old = json.loads(json.dumps(now))
    del old["episode"]["post_push_occupancy"], old["episode"]["post_push_forget"]
    as_run = {"budget": 2, "episode": config_json(EpisodeConfig(post_push_occupancy="model"))}
    assert config_difference(upgrade_recorded(old), as_run) is None
    tempered = {"budget": 2, "episode": config_json(EpisodeConfig(post_push_occupancy="tempered"))}
    diff = config_difference(upgrade_recorded(old), tempered)
    assert diff == "episode.post_push_occupancy: 'model' recorded, 'tempered' now"
    forget = {"budget": 2, "episode": config_json(EpisodeConfig(post_push_forget=0.5))}
    diff = config_difference(upgrade_recorded(old), forget)
    assert diff == "episode.post_push_forget: None recorded, 0.5 now"
