"""`mem eval-planning` + `mem report` on real episodes: trials, the process pool and Ray give
the same episodes (and the same `mem generate` data), resume repeats nothing, an interrupted
or killed run leaves no worker behind and completes on rerun, provenance is recorded."""

import hashlib
import json
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from processes import descendants

from mem_maniskill.cli import main
from mem_maniskill.cnabu.data import read_shard
from mem_maniskill.cnabu.generate import GenerateConfig, generate
from mem_maniskill.cnabu.inference import default_weights
from mem_maniskill.eval.planning_eval import EvalPlanningConfig, evaluate
from mem_maniskill.eval.provenance import RUN_KEYS
from mem_maniskill.fileio import LOCK_NAME
from mem_maniskill.parallel import connect_ray
from mem_maniskill.planning.loop import EpisodeConfig

SMALL = EpisodeConfig(camera_width=160, camera_height=120)
TIMING = {"view_selection_s", "push_selection_s", "iteration_s", "seconds"}
EPISODES = ("random-view/200001/0", "random-view/200001/1")


def _suite(out, **kw) -> EvalPlanningConfig:
    """Two episodes: random-view on one scene in trials 0 and 1, 2 actions each."""
    kw = {"methods": ("random-view",), "seeds": "200001", "trials": 2, "budget": 2, **kw}
    return EvalPlanningConfig(out=out, workers=2, episode=SMALL, **kw)


def _read(out, episode: str) -> tuple[dict, list[dict]]:
    summary = json.loads((out / episode / "summary.json").read_text())
    steps = [json.loads(x) for x in (out / episode / "steps.jsonl").read_text().splitlines()]
    return summary, steps


def _untimed(d: dict) -> dict:
    return {k: v for k, v in d.items() if k not in TIMING}


@pytest.fixture(scope="module")
def pool_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pool")
    return out, evaluate(_suite(out))


def test_report_tables_and_curves(pool_run, tmp_path):
    out, result = pool_run
    row = result["methods"]["random-view"]
    assert (row["episodes"], row["scenes"], result["marks"]) == (2, 1, [])
    assert 0.05 < row["sem_miou"]["mean"] <= 1
    assert row["sem_miou"]["low"] <= row["sem_miou"]["mean"] <= row["sem_miou"]["high"]
    assert row["num_pushes"]["mean"] == 0.0 and row["collision_pct"]["mean"] == 0.0
    assert row["push_selection_s"] is None and row["iteration_s"] > 0
    md = (out / "cli.md").read_text()  # the suite's page, in the results folder
    assert "| random-view | " in md and "0.839 ± 0.002" in md  # the paper's Occ. mIoU beside
    assert "2 of 2 episodes finished" in md
    assert (out / "cli" / "miou_curves.png").stat().st_size > 5000
    assert len((out / "eval.log").read_text().splitlines()) == 3  # start + one per episode
    # mem report --out DIR writes the same page into a docs folder
    main(["report", "--out", str(out), "--docs", str(tmp_path)])
    assert (tmp_path / "cli.md").read_text() == md
    # and its summaries alone write it again
    main(["report", "--summaries", str(tmp_path / "cli.json"), "--docs", str(tmp_path / "again")])
    assert (tmp_path / "again" / "cli.md").read_text() == md


def test_trials_differ_and_resume_runs_nothing(pool_run):
    out, result = pool_run
    (s0, steps0), (s1, steps1) = (_read(out, e) for e in EPISODES)
    assert (s0["trial"], s1["trial"]) == (0, 1)
    assert steps0[0]["position"] != steps1[0]["position"]  # random views of another trial
    assert s0["config"]["trial"] == 0 and s0["config"]["episode"]["camera_width"] == 160
    stamp = (out / EPISODES[0] / "summary.json").stat().st_mtime_ns
    first = json.loads((out / "provenance.json").read_text())
    assert evaluate(_suite(out)) == result
    assert (out / EPISODES[0] / "summary.json").stat().st_mtime_ns == stamp
    again = json.loads((out / "provenance.json").read_text())
    assert {k: v for k, v in again.items() if k != "resumed"} == {
        k: v for k, v in first.items() if k != "resumed"
    }  # the first run's record is kept
    assert [set(r) for r in again["resumed"]] == [set(RUN_KEYS)]  # and this run appended
    with pytest.raises(ValueError, match=r"\(budget: 2 recorded, 3 now\)"):
        evaluate(_suite(out, budget=3))


@pytest.fixture(scope="module")
def ray_local():
    """A local Ray instance of 2 CPUs (the jobs' `ray="local"` joins it)."""
    ray = pytest.importorskip("ray")
    connect_ray("local", 2)
    yield
    ray.shutdown()


def test_local_ray_workers_run_at_normal_priority_on_the_loopback_address(ray_local):
    import ray

    niceness = ray.remote(lambda: __import__("os").nice(0))  # a lambda travels by value
    assert ray.get(niceness.remote()) == 0  # Ray's default is 15
    assert {n["NodeManagerAddress"] for n in ray.nodes()} == {"127.0.0.1"}  # not routable


def _same_episodes(a, b) -> None:
    """Results folders `a` and `b` hold the same episodes (timings aside)."""
    for episode in EPISODES:
        (sa, steps_a), (sb, steps_b) = _read(a, episode), _read(b, episode)
        assert _untimed(sa) == _untimed(sb)
        assert [_untimed(s) for s in steps_a] == [_untimed(s) for s in steps_b]


def test_ray_gives_the_episodes_of_the_pool(pool_run, ray_local, tmp_path):
    out, _ = pool_run
    evaluate(_suite(tmp_path, ray="local"))
    _same_episodes(out, tmp_path)
    assert "on ray local" in (tmp_path / "eval.log").read_text()


def test_provenance_records_what_ran(pool_run):
    out, _ = pool_run
    record = json.loads((out / "provenance.json").read_text())
    keys = {"schema", "commit", "dirty", "command", "machine", "python", "torch", "weights"}
    assert set(record) == keys | {"resumed"} and record["schema"] == 1
    assert record["commit"] is None or len(record["commit"]) == 40
    assert record["dirty"] in (None, True, False) and "cores" in record["machine"]
    shipped = default_weights("obs")
    assert record["weights"] == {shipped.name: hashlib.sha256(shipped.read_bytes()).hexdigest()}


def _gone(pids: list[int], seconds: float) -> bool:
    """Whether every process of `pids` has ended (zombies count) within `seconds`."""

    def running(pid: int) -> bool:
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] != "Z"
        except FileNotFoundError:
            return False

    deadline = time.time() + seconds
    while any(map(running, pids)) and time.time() < deadline:
        time.sleep(0.1)
    return not any(map(running, pids))


def _driver(args: list[str]) -> subprocess.Popen:
    """`mem ARGS` as a terminal's foreground process: Ctrl-C raises KeyboardInterrupt even
    when pytest runs in a background job of a non-interactive shell (SIGINT ignored)."""
    code = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
    code += "import sys; from mem_maniskill.cli import main; main(sys.argv[1:])"
    return subprocess.Popen([sys.executable, "-c", code, *args], stderr=subprocess.PIPE, text=True)


def _wait_for(log, text: str, count: int, proc) -> None:
    deadline = time.time() + 300
    while not log.is_file() or log.read_text().count(text) < count:
        assert proc.poll() is None and time.time() < deadline, "the run did not get there"
        time.sleep(0.1)


def test_interrupted_or_killed_run_completes_on_rerun(pool_run, tmp_path):
    """The pool run's folder without its episodes: Ctrl-C after the first finished keeps it
    and ends the run at once (exit 130); kill -9 of the driver while the second is in flight
    takes its workers along; the rerun runs the second alone and gives the pool's episodes."""
    out, _ = pool_run
    shutil.copytree(out, tmp_path, dirs_exist_ok=True)
    kept, lost = (tmp_path / e for e in EPISODES)
    for e in (kept, lost):
        shutil.rmtree(e)
    log = tmp_path / "eval.log"
    finished = log.read_text().count(" steps (")
    args = ["eval-planning", "--methods", "random-view", "--seeds", "200001", "--trials", "2"]
    args += ["--budget", "2", "--workers", "1", "--out", str(tmp_path)]
    args += ["--episode.camera-width", "160", "--episode.camera-height", "120"]

    proc = _driver(args)
    _wait_for(log, " steps (", finished + 1, proc)  # the first episode is written
    below = descendants(proc.pid)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 130  # the episode in flight is ended, not waited for
    stderr = proc.stderr.read()
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert _gone(below, 5)
    assert (kept / "summary.json").is_file() and not (lost / "summary.json").exists()
    assert "interrupted: 1 of 2 episodes finished" in log.read_text()
    assert not (tmp_path / LOCK_NAME).exists()
    stamp = (kept / "summary.json").stat().st_mtime_ns

    proc = _driver(args)
    _wait_for(log, "1 of 2 episodes to run", 1, proc)
    time.sleep(2.0)  # the lost episode is in flight
    below = descendants(proc.pid)
    assert below and proc.poll() is None
    proc.kill()  # the driver alone: no handler runs
    proc.wait()
    assert _gone(below, 5)  # its worker did not run on
    assert not (lost / "summary.json").exists()

    main(args)
    assert (kept / "summary.json").stat().st_mtime_ns == stamp  # not repeated
    summaries = json.loads((tmp_path / "cli.json").read_text())
    assert (len(summaries["episodes"]), summaries["total"]) == (2, 2)
    text = log.read_text()
    assert text.count("1 of 2 episodes to run") == 2  # the killed run and the rerun
    assert text.count(" steps (") == finished + 2  # each lost episode, once
    _same_episodes(out, tmp_path)


@pytest.mark.slow  # two env start-ups and a scene: minutes on a busy 2-core machine
def test_generate_on_ray_gives_the_data_of_the_pool(ray_local, tmp_path):
    base = dict(split="val", scenes=1, views=2, max_tries=20, camera_width=160, camera_height=120)
    generate(GenerateConfig(out=tmp_path / "pool", workers=1, **base))
    generate(GenerateConfig(out=tmp_path / "ray", ray="local", **base))
    (_, [a]), (_, [b]) = (read_shard(tmp_path / d / "shard_00000.h5") for d in ("pool", "ray"))
    assert a.seed == b.seed and a.num_views == b.num_views == 2
    for name in ("gt_occupancy", "gt_semantics", "ev_occupied", "ev_free", "ev_semantic"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.actions, b.actions)
