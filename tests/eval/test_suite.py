"""Benchmark suites: the shipped suite files, every check that runs before any episode, and
what keeps a results folder to one suite with one set of settings."""

import json
import os
from dataclasses import replace

import pytest

from mem_maniskill.eval import hardness
from mem_maniskill.eval.belief_eval import parse_seeds
from mem_maniskill.eval.episode import max_budget
from mem_maniskill.eval.hardness import hard_seeds
from mem_maniskill.eval.planning_eval import EvalPlanningConfig, evaluate
from mem_maniskill.eval.report import paper_values
from mem_maniskill.eval.reveal_eval import EvalRevealConfig
from mem_maniskill.eval.suite import (
    RESULTS_SCHEMA,
    EpisodeKey,
    Suite,
    check_folder,
    config_difference,
    folder_suite,
    pending_episodes,
    read_suite,
)
from mem_maniskill.fileio import LOCK_NAME
from mem_maniskill.mapping.post_push import PostPushTrack
from mem_maniskill.planning.loop import METHODS, EpisodeConfig, episode_seed

PAPER_ROWS = {
    "rl-cnabu-view", "rl-cnabu-view-privileged", "pomdp-cnabu-view", "random-view",
    "rl-cnabu-push", "pomdp-cnabu-push", "pomdp-cnabu-push-tof", "pomdp-cnabu-informed",
    "pomdp-cnabu-informed-uo",
}  # fmt: skip


def test_shipped_suites():
    paper = EvalPlanningConfig(suite="tasks/benchmark/paper.yaml").resolve()
    assert (paper.name, paper.trials, paper.budget, paper.hard_scenes) == ("paper", 3, 40, True)
    assert set(paper.methods) == PAPER_ROWS <= set(METHODS)  # every row of the paper
    assert paper.episode.completion == 0.99 and paper.episode.informed.k == (2.0, 3.0, 4.0, 5.0)
    quick = EvalPlanningConfig(suite="tasks/benchmark/quick.yaml").resolve()
    assert quick.methods == (
        "random-view", "pomdp-cnabu-view", "pomdp-cnabu-push", "pomdp-cnabu-informed",
    )  # fmt: skip
    assert (len(quick.seeds), quick.trials, quick.budget) == (6, 1, 20)
    assert len(quick.episodes()) == 24
    # 3 trials of every method but POMDP-CNABU-View, whose trials would be one episode
    assert len(paper.episodes()) == 25 * (3 * (len(paper.methods) - 1) + 1)
    assert {k.trial for k in paper.episodes() if k.method == "pomdp-cnabu-view"} == {0}
    assert {k.trial for k in paper.episodes() if k.method == "pomdp-cnabu-push"} == {0, 1, 2}
    pays = EvalPlanningConfig(suite="tasks/benchmark/informed_25.yaml").resolve()
    assert list(pays.seeds) == list(paper.seeds) and (pays.trials, pays.budget) == (1, 40)
    assert pays.methods == ("pomdp-cnabu-view", "pomdp-cnabu-informed") and pays.hard_scenes
    val = EvalPlanningConfig(suite="tasks/benchmark/val_informed.yaml").resolve()
    assert val.methods == pays.methods and all(100000 <= s < 101000 for s in val.seeds)
    views = EvalPlanningConfig(suite="tasks/benchmark/val_views.yaml").resolve()
    assert views.methods == ("random-view", "pomdp-cnabu-view") and views.seeds == val.seeds
    # the view policy as the paper runs it: chosen on val, reported on the paper's scenes
    rl_val = EvalPlanningConfig(suite="tasks/benchmark/val_rl_views.yaml").resolve()
    rl_test = EvalPlanningConfig(suite="tasks/benchmark/views_25.yaml").resolve()
    assert rl_val.seeds[:6] == val.seeds and len(rl_val.seeds) == 14
    assert list(rl_test.seeds) == list(paper.seeds) and (rl_test.trials, rl_test.budget) == (3, 40)
    assert rl_test.methods == ("random-view", "pomdp-cnabu-view", "rl-cnabu-view")
    assert len(rl_test.episodes()) == 25 * (3 + 1 + 3)
    for suite in (rl_val, rl_test):
        assert suite.episode.repeats.policy_samples == 0 and "rl-cnabu-view" in suite.methods


def test_paper_values_transcribe_tables_one_and_two():
    rows = paper_values()
    assert set(rows) == PAPER_ROWS
    assert rows["pomdp-cnabu-push"].sem_miou == [0.720, 0.019]
    assert rows["pomdp-cnabu-push"].iteration_s == [40.093, 10.095]  # Table I
    assert rows["rl-cnabu-push"].view_selection_s == [0.022, 0.001]
    assert rows["pomdp-cnabu-informed-uo"].collision_pct == 9.33
    assert rows["random-view"].mad_m is None  # "-" in Table II


def test_suite_flags_and_yaml_do_not_mix(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("budget: 3\nsteps: 4\n")
    with pytest.raises(ValueError, match=r"bad.yaml: unknown key\(s\) \['steps'\]"):
        EvalPlanningConfig(suite=bad).resolve()
    with pytest.raises(ValueError, match="budget: given both as a flag and in the suite"):
        EvalPlanningConfig(suite="tasks/benchmark/quick.yaml", budget=5).resolve()
    paper = "tasks/benchmark/paper.yaml"
    with pytest.raises(ValueError, match="episode.completion: given both"):
        EvalPlanningConfig(suite=paper, episode=EpisodeConfig(completion=0.9)).resolve()
    # a flag the suite leaves alone is kept
    suite = EvalPlanningConfig(suite=paper, episode=EpisodeConfig(camera_width=160)).resolve()
    assert suite.episode.camera_width == 160 and suite.episode.completion == 0.99


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ('hard_scenes: "no"', "hard_scenes='no': expected a bool"),
        ("budget: 1.9", "budget=1.9: expected an integer"),
        ("trials: two", "trials='two': expected an integer"),
        ("methods: random-view", "methods='random-view': expected a list"),
        ("seeds: 200001.5", "seeds=200001.5: expected a str or seeds=200001.5: expected a list"),
        ("episode: fast", "episode='fast': expected a mapping"),
        ("episode: {completion: high}", "episode.completion='high': expected a number"),
    ],
)
def test_suite_yaml_values_are_typed(tmp_path, line, message):
    """A suite file is read as strictly as a task file: no "no" as True, no 1.9 as 1, no
    string as a list of its letters; the error names the file and the key."""
    suite = tmp_path / "s.yaml"
    suite.write_text(f"methods: [random-view]\nseeds: [200001]\n{line}\n")
    with pytest.raises(ValueError, match=rf"s.yaml: .*{message}"):
        EvalPlanningConfig(suite=suite).resolve()


def test_budget_is_bounded_by_the_env_step_limit(tmp_path):
    import gymnasium as gym

    assert max_budget() == gym.spec("MEM-Shelf-v1").max_episode_steps
    top = max_budget()
    Suite("x", ("random-view",), [200001], budget=top).validate()
    for budget in (top + 1, 10**22, 0):
        with pytest.raises(ValueError, match=rf"budget={budget}: allowed 1..{top}"):
            Suite("x", ("random-view",), [200001], budget=budget).validate()
    suite = tmp_path / "s.yaml"
    suite.write_text(f"methods: [random-view]\nseeds: [200001]\nbudget: {top + 1}\n")
    with pytest.raises(ValueError, match=rf"budget={top + 1}: allowed"):
        evaluate(EvalPlanningConfig(suite=suite, out=tmp_path / "out"))
    assert not (tmp_path / "out").exists()


def test_a_seed_or_method_listed_twice_is_refused(tmp_path):
    out = tmp_path / "out"
    cfg = EvalPlanningConfig(methods=("random-view",), seeds="200000,200000", out=out)
    with pytest.raises(ValueError, match=r"seeds: \[200000\] listed more than once"):
        evaluate(cfg)
    with pytest.raises(ValueError, match=r"methods: \['random-view'\] listed more than once"):
        evaluate(replace(cfg, seeds="200000", methods=("random-view", "random-view")))
    assert not out.exists()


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


def _finished(out, key: EpisodeKey, config: dict, steps: int = 0) -> None:
    """A finished episode's files as eval-planning writes them (`steps` view records)."""
    folder = key.folder(out)
    folder.mkdir(parents=True, exist_ok=True)
    line = {"step": 0, "kind": "view", "vig_nbv": 1.0, "vig_push": [], "push_candidates": 0}
    line |= {"certainty": 0.1, "displacement_m": 0.0, "view_selection_s": 0.1}
    line |= {"iteration_s": 0.2, "position": [0, 0, 0], "target": [0, 0, 0]}
    (folder / "steps.jsonl").write_text("".join(json.dumps(line) + "\n" for _ in range(steps)))
    (folder / "summary.json").write_text(json.dumps({"steps": steps, "config": config}))


def _suite_json(out, suite: Suite) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "suite.json").write_text(json.dumps(suite.to_json()))


def test_results_folder_of_another_suite_or_config(tmp_path):
    suite = Suite("quick", ("random-view",), [200001, 200002], trials=1, budget=2)
    key = EpisodeKey("random-view", 200001, 0)
    _finished(tmp_path, key, suite.episode_config(key))
    with pytest.raises(ValueError, match="episodes without a suite.json"):
        check_folder(tmp_path, suite)
    _suite_json(tmp_path, suite)
    check_folder(tmp_path, suite)
    with pytest.raises(ValueError, match="holds results of suite 'quick', this is suite 'paper'"):
        check_folder(tmp_path, Suite("paper", suite.methods, suite.seeds))
    assert pending_episodes(tmp_path, suite).todo == [EpisodeKey("random-view", 200002, 0)]
    longer = Suite("quick", suite.methods, suite.seeds, trials=1, budget=3)
    with pytest.raises(ValueError, match=r"random-view/200001/0 \(budget: 2 recorded, 3 now\)"):
        pending_episodes(tmp_path, longer)
    assert len(pending_episodes(tmp_path, longer, rerun_changed=True).todo) == 2
    small = Suite("quick", suite.methods, suite.seeds, 1, 2, EpisodeConfig(camera_width=160))
    with pytest.raises(ValueError, match="episode.camera_width: 320 recorded, 160 now"):
        pending_episodes(tmp_path, small)


def test_a_folder_keeps_one_suite_s_settings(tmp_path):
    """A results folder may gain scenes and methods run with its settings; another budget,
    trial count, episode config or weights file is refused, even for new scenes only (their
    episodes would be the only ones compared)."""
    first = Suite("cli", ("random-view", "rl-cnabu-view"), [200001], trials=1, budget=2)
    _suite_json(tmp_path, first)
    check_folder(tmp_path, replace(first, seeds=[200002]))  # a new scene
    check_folder(tmp_path, replace(first, methods=("pomdp-cnabu-view",)))  # a new method
    (tmp_path / "other.zip").write_bytes(b"another policy")
    other_policy = replace(first.episode, policy=tmp_path / "other.zip")
    for change, diff in [
        ({"seeds": [200002], "budget": 3}, "budget: 2 recorded, 3 now"),
        ({"trials": 2}, "trials: 1 recorded, 2 now"),
        ({"episode": EpisodeConfig(completion=0.9)}, "episode.completion: 0.99 recorded"),
        ({"episode": other_policy}, "episode.policy: None recorded"),
    ]:
        with pytest.raises(ValueError, match=rf"other settings \({diff}.*--rerun-changed"):
            check_folder(tmp_path, replace(first, **change))
        check_folder(tmp_path, replace(first, **change), rerun_changed=True)
    # A config recorded before a field existed reads with the field's default.
    recorded = json.loads((tmp_path / "suite.json").read_text())
    del recorded["episode"]["post_push_track"]
    (tmp_path / "suite.json").write_text(json.dumps(recorded))
    check_folder(tmp_path, first)
    with pytest.raises(ValueError, match="episode.post_push_track.enabled: False recorded"):
        track = replace(first.episode, post_push_track=PostPushTrack(enabled=True))
        check_folder(tmp_path, replace(first, episode=track))
    # The weights a method loads are part of its settings.
    recorded = json.loads((tmp_path / "suite.json").read_text())
    recorded["weights"]["rl-cnabu-view"]["policy"] = "0123456789abcdef"
    (tmp_path / "suite.json").write_text(json.dumps(recorded))
    check_folder(tmp_path, replace(first, methods=("random-view",)))
    with pytest.raises(ValueError, match="weights.rl-cnabu-view.policy: '0123456789abcdef'"):
        check_folder(tmp_path, first)
    # A field whose default is not what the episodes recorded before it did reads with what
    # they did: a folder run before the rollout veto existed ran without it.
    _suite_json(tmp_path, first)
    recorded = json.loads((tmp_path / "suite.json").read_text())
    del recorded["episode"]["rollout_veto"]
    (tmp_path / "suite.json").write_text(json.dumps(recorded))
    with pytest.raises(ValueError, match="episode.rollout_veto: False recorded, True now"):
        check_folder(tmp_path, first)
    check_folder(tmp_path, replace(first, episode=replace(first.episode, rollout_veto=False)))


def test_a_changed_budget_on_new_seeds_is_refused_before_anything_runs(tmp_path):
    out = tmp_path / "out"
    _suite_json(out, Suite("cli", ("random-view",), [200001], trials=1, budget=2))
    before = (out / "suite.json").read_text()
    cfg = EvalPlanningConfig(methods=("random-view",), seeds="200002", budget=3, out=out)
    with pytest.raises(ValueError, match=r"other settings \(budget: 2 recorded, 3 now"):
        evaluate(cfg)
    assert (out / "suite.json").read_text() == before
    assert sorted(p.name for p in out.iterdir()) == ["suite.json"]  # and the lock released


def test_rerun_changed_runs_every_changed_episode_of_the_folder(tmp_path):
    """With --rerun-changed the folder moves to the new settings as a whole: the changed
    episodes of methods and scenes this run does not name run again too."""
    first = Suite("cli", ("random-view", "pomdp-cnabu-view"), [200001, 200002], budget=2)
    _suite_json(tmp_path, first)
    for key in first.episodes():
        _finished(tmp_path, key, first.episode_config(key), steps=2)
    now = Suite("cli", ("random-view",), [200002], budget=3)
    todo = pending_episodes(tmp_path, now, rerun_changed=True).todo
    assert set(todo) == set(first.episodes())
    assert pending_episodes(tmp_path, replace(now, budget=2)).todo == []


def test_broken_episode_files_are_named_and_run_again(tmp_path):
    suite = Suite("cli", ("random-view",), [200001, 200002, 200003, 200004], budget=2)
    _suite_json(tmp_path, suite)
    keys = suite.episodes()
    for key in keys:
        _finished(tmp_path, key, suite.episode_config(key), steps=2)
    assert pending_episodes(tmp_path, suite).todo == []
    summary = keys[0].folder(tmp_path) / "summary.json"
    summary.write_text(summary.read_text()[:20])  # truncated
    (keys[1].folder(tmp_path) / "steps.jsonl").write_text("")  # emptied
    steps = keys[2].folder(tmp_path) / "steps.jsonl"
    steps.write_text(steps.read_text().splitlines()[0] + "\n")  # one of its two lines
    pending = pending_episodes(tmp_path, suite)
    assert pending.todo == keys[:3]
    assert "200001/0/summary.json: not valid JSON" in pending.broken[0]
    assert "200002/0/steps.jsonl: 0 steps, its summary.json counts 2" in pending.broken[1]
    assert "200003/0/steps.jsonl: 1 steps, its summary.json counts 2" in pending.broken[2]
    (tmp_path / "suite.json").write_text('{"schema": 1, "name": "cli", "meth')
    with pytest.raises(ValueError, match=r"suite.json: not valid JSON"):
        check_folder(tmp_path, suite)


def test_a_results_folder_of_another_schema_is_refused(tmp_path):
    suite = Suite("cli", ("random-view",), [200001], budget=2)
    _suite_json(tmp_path, suite)
    assert read_suite(tmp_path).budget == 2
    recorded = json.loads((tmp_path / "suite.json").read_text())
    assert recorded["schema"] == RESULTS_SCHEMA
    for schema in (None, RESULTS_SCHEMA + 1):
        recorded["schema"] = schema
        (tmp_path / "suite.json").write_text(json.dumps(recorded))
        with pytest.raises(ValueError, match=rf"results schema {schema!r}, this version"):
            check_folder(tmp_path, suite)
        with pytest.raises(ValueError, match="results schema"):
            read_suite(tmp_path)


def test_a_folder_another_run_writes_is_refused(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_NAME).write_text(str(os.getpid()))  # a live process owns it
    cfg = EvalPlanningConfig(methods=("random-view",), seeds="200001", budget=2, out=out)
    with pytest.raises(RuntimeError, match=rf"another run \(pid {os.getpid()}\) is writing"):
        evaluate(cfg)
    assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]


def test_a_folder_that_gains_methods_records_them_all(tmp_path):
    """suite.json of a folder that gained a method lists the earlier ones too (the report
    covers the folder), while a run still runs only the methods it was given."""
    assert folder_suite(tmp_path, Suite("cli", ("random-view",), [200001])).methods == (
        "random-view",
    )
    first = Suite("cli", ("random-view", "pomdp-cnabu-view"), [200001, 200002], trials=1)
    _suite_json(tmp_path, first)
    later = Suite("cli", ("rl-cnabu-view", "random-view"), [200002, 200003], trials=1)
    merged = folder_suite(tmp_path, later)
    assert merged.methods == ("random-view", "pomdp-cnabu-view", "rl-cnabu-view")
    assert merged.seeds == [200001, 200002, 200003] and merged.trials == 1
    assert {k.method for k in pending_episodes(tmp_path, later).todo} == set(later.methods)


def test_config_difference_names_the_nested_field():
    a = {"budget": 2, "episode": {"selector": {"delta_view": 2.0}}}
    b = {"budget": 2, "episode": {"selector": {"delta_view": 1.0}}}
    assert config_difference(a, b) == "episode.selector.delta_view: 2.0 recorded, 1.0 now"
    assert config_difference(a, a) is None


def test_episode_seed_per_trial():
    assert episode_seed(200001, 0) == 200001  # one-trial runs keep their episodes
    seeds = {episode_seed(s, t) for s in (200001, 200002) for t in range(3)}
    assert len(seeds) == 6
    with pytest.raises(ValueError, match="trial=-1"):
        episode_seed(1, -1)


def test_benchmark_scenes_pass_the_hardness_filter(tmp_path, monkeypatch):
    paper = EvalPlanningConfig(suite="tasks/benchmark/paper.yaml").resolve()
    quick = EvalPlanningConfig(suite="tasks/benchmark/quick.yaml").resolve()
    assert list(quick.seeds) == list(paper.seeds[:6]) and len(paper.seeds) == 25
    assert parse_seeds(EvalRevealConfig().seeds) == list(quick.seeds)  # eval-reveal's default
    # The suites' first scene passes the filter live (it alone is not listed), the test
    # split's first one fails it. That they are the first hard test seeds: the slow test.
    suite = Suite("x", ("random-view",), [paper.seeds[0], 200000], hard_scenes=True)
    cache = tmp_path / "out" / "hardness.json"
    with pytest.raises(ValueError, match=r"seeds: 200000 \(\d hidden objects\) fail the hardness"):
        suite.validate(hardness_cache=cache)
    # The verdicts are kept: a rerun (a resumed suite) reads them and measures nothing.
    scenes = json.loads(cache.read_text())["scenes"]
    assert {int(k): v["hard"] for k, v in scenes.items()} == {paper.seeds[0]: True, 200000: False}
    monkeypatch.setattr(hardness, "scene_hardness", lambda *a, **k: pytest.fail("measured again"))
    with pytest.raises(ValueError, match=r"seeds: 200000 \("):
        suite.validate(hardness_cache=cache)
    Suite("x", ("random-view",), [paper.seeds[0]], hard_scenes=True).validate(cache)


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
    assert set(suite.episode_config(EpisodeKey("random-view", 200001, 0))["weights"]) == {
        "obs_weights"
    }
    other = tmp_path / "other.zip"
    other.write_bytes(b"not the shipped policy")
    mine = Suite("quick", suite.methods, suite.seeds, 1, 2, EpisodeConfig(policy=other))
    changed = mine.episode_config(EpisodeKey("rl-cnabu-view", 200001, 0))
    assert config_difference(rl, changed).startswith("episode.policy")
