"""`mem report`: the page, its summaries file and the page written again from it alone; every
committed page under docs/results/ is what its committed summaries give."""

import json
from pathlib import Path

import pytest
from report_folders import SEEDS, SUITE, step, tiny_folder, write_folder

from mem_maniskill.cli import main
from mem_maniskill.eval.aggregate import read_summaries
from mem_maniskill.eval.report import regenerate, report
from mem_maniskill.eval.suite import EpisodeKey, Suite

DOCS = Path(__file__).resolve().parents[2] / "docs" / "results"
PROVENANCE = {
    "schema": 1, "commit": "0123abc", "dirty": True, "command": "mem eval-planning --suite s.yaml",
    "machine": "box (8 CPUs)", "python": "3.11.2", "torch": "2.13.0",
    "weights": {"cnabu_obs.pt": "ab" * 32},
    "resumed": [{"command": "mem eval-planning", "commit": "4567def"}, {"commit": "0123abc"}],
}  # fmt: skip


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A results folder (2 methods x 3 scenes x 2 trials x 12 actions, one trial of the view
    ranking) and its page."""
    out = tiny_folder(tmp_path_factory.mktemp("tiny") / "runs")
    docs = out.parent / "docs"
    main(["report", "--out", str(out), "--docs", str(docs)])
    return out, docs


def test_page_summaries_and_figure(tiny):
    _, docs = tiny
    md = (docs / "tiny.md").read_text()
    assert (docs / "tiny" / "miou_curves.png").stat().st_size > 5000
    assert "(tiny/miou_curves.png)" in md
    assert "Run: provenance not recorded" in md
    assert "9 of 9 episodes finished" in md  # one trial of the view ranking
    assert "(pomdp-cnabu-view: one trial, its episodes make no random choices)" in md
    # the paper's value beside ours, the maps after 10 of 12 actions
    assert "| pomdp-cnabu-view | " in md and "0.862 ± 0.001" in md and "Sem. @10" in md
    s = read_summaries(docs / "tiny.json")
    assert (s.name, s.suite, s.methods, s.pushing) == (
        "tiny", "tiny", ["pomdp-cnabu-view", "pomdp-cnabu-push"], ["pomdp-cnabu-push"]
    )  # fmt: skip
    e = next(e for e in s.episodes if e.method == "pomdp-cnabu-push")
    assert e.actions == "vvvPvvvvvvvv" and len(e.sem_miou) == 12
    assert (e.num_pushes, e.falls, e.collision, e.displacement_m) == (1, 1, True, 0.04)


def test_summaries_alone_write_the_same_page(tiny, tmp_path, capsys):
    _, docs = tiny
    main(["report", "--summaries", str(docs / "tiny.json"), "--docs", str(tmp_path)])
    assert (tmp_path / "tiny.md").read_bytes() == (docs / "tiny.md").read_bytes()
    assert (tmp_path / "tiny.json").read_bytes() == (docs / "tiny.json").read_bytes()
    assert (tmp_path / "tiny" / "miou_curves.png").is_file()
    assert "# Results: tiny" in capsys.readouterr().out
    # another name and bootstrap: recorded in the new summaries, stated on the page
    args = ["report", "--summaries", str(docs / "tiny.json"), "--docs", str(tmp_path)]
    main(args + ["--name", "again", "--resamples", "500", "--bootstrap-seed", "3"])
    again = read_summaries(tmp_path / "again.json")
    assert (again.name, again.bootstrap.resamples, again.bootstrap.seed) == ("again", 500, 3)
    assert "500 resamples, seed 3" in (tmp_path / "again.md").read_text()


def test_tables_of_the_tiny_folder(tiny, tmp_path):
    out, _ = tiny
    t = report(out, tmp_path)
    view, push = t["methods"]["pomdp-cnabu-view"], t["methods"]["pomdp-cnabu-push"]
    assert list(t["methods"]) == list(SUITE.methods)  # the suite's order
    assert (view["episodes"], view["scenes"], push["num_pushes"]["mean"]) == (3, 3, 1.0)
    assert push["collision_pct"]["mean"] == 100.0 and t["marks"] == [10]
    # paired by scene: +0.05 on two scenes, -0.03 on the third
    sem = t["paired"]["pomdp-cnabu-push"]["sem_miou"]
    assert (sem["higher"], sem["lower"]) == (2, 1)
    assert sem["diff"]["mean"] == pytest.approx((0.05 + 0.05 - 0.03) / 3, abs=1e-4)
    assert sem["diff"]["low"] < sem["diff"]["mean"] < sem["diff"]["high"]
    gain = t["pushing"]["pomdp-cnabu-push"]
    assert gain["immediate_sem"]["mean"] == pytest.approx(-0.1, abs=1e-4)
    assert gain["recovery_sem"]["mean"] == pytest.approx(0.04, abs=1e-4)
    assert gain["immediate_sem"]["n"] == 6 and gain["final_gain_sem"] == sem["diff"]
    assert (tmp_path / "tiny.md").is_file()  # into the docs folder given, not the results'


def test_provenance_is_shown_when_recorded(tiny, tmp_path):
    out, _ = tiny
    folder = tmp_path / "runs"
    write_folder(folder, SUITE, {EpisodeKey("pomdp-cnabu-view", SEEDS[0], 0): _views(12)})
    (folder / "provenance.json").write_text(json.dumps(PROVENANCE))
    report(folder)  # eval-planning's page: into the results folder
    md = (folder / "tiny.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("Run: "))
    assert "`0123abc`, with uncommitted changes" in line and "box (8 CPUs)" in line
    assert "`mem eval-planning --suite s.yaml`" in line
    assert "resumed 2 time(s), at commit(s) `4567def`." in line  # the commits besides the first
    assert f"Weights (sha256): `cnabu_obs.pt` {'ab' * 32}." in md
    assert "1 of 9 episodes finished" in md
    (folder / "provenance.json").write_text(
        json.dumps({**PROVENANCE, "commit": None, "dirty": None})
    )
    report(folder)
    assert "Run: commit not recorded (not a git checkout); `mem" in (folder / "tiny.md").read_text()
    (folder / "provenance.json").write_text(json.dumps({**PROVENANCE, "schema": 2}))
    with pytest.raises(ValueError, match="provenance.json: schema 2"):
        report(folder)


def _views(n: int) -> list:
    return [step(k, "view", 0.3 + 0.01 * k) for k in range(1, n + 1)]


def test_analysis_modes_are_labelled(tmp_path):
    suite = Suite("labels", ("random-view", "rl-cnabu-view-privileged"), [1], budget=3)
    eps = {EpisodeKey(m, 1, 0): _views(3) for m in suite.methods}
    report(write_folder(tmp_path, suite, eps))
    md = (tmp_path / "labels.md").read_text()
    assert "| rl-cnabu-view-privileged † |" in md and "| random-view |" in md
    assert "† An analysis mode" in md
    assert "No scene has episodes of both pomdp-cnabu-view" in md  # no baseline here


def test_without_pomdp_view_the_page_pairs_with_the_policys_own_views(tmp_path):
    suite = Suite("rl", ("rl-cnabu-view", "rl-cnabu-push"), [1, 2], budget=3)
    eps = {EpisodeKey("rl-cnabu-view", s, 0): _views(3) for s in (1, 2)}
    for s, last in ((1, 0.45), (2, 0.25)):  # 0.33 for the views: +0.12 and -0.08
        eps[EpisodeKey("rl-cnabu-push", s, 0)] = [
            *_views(1),
            step(2, "push", 0.3),
            step(3, "view", last),
        ]
    report(write_folder(tmp_path, suite, eps))
    md = (tmp_path / "rl.md").read_text()
    assert "## Against view-only (rl-cnabu-view), paired by scene" in md
    row = next(
        line for line in md.splitlines() if line.startswith("| rl-cnabu-push | ") and "of 2" in line
    )
    assert "+0.020" in row and "1 / 1 of 2" in row


@pytest.mark.parametrize("bad", ["../elsewhere", "no-such-method"])
def test_unregistered_method_names_in_suite_json_are_refused(tmp_path, bad, capsys):
    folder = write_folder(tmp_path / "runs", SUITE, {})
    data = json.loads((folder / "suite.json").read_text())
    (folder / "suite.json").write_text(json.dumps({**data, "methods": ["random-view", bad]}))
    with pytest.raises(ValueError, match=f"suite.json: methods: '{bad}' is not a method; allowed"):
        report(folder)
    with pytest.raises(SystemExit) as exit_:
        main(["report", "--out", str(folder), "--docs", str(tmp_path / "docs")])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.startswith("mem: error: ") and not (tmp_path / "docs").exists()


def test_bad_report_inputs_name_the_field(tmp_path):
    with pytest.raises(ValueError, match="give exactly one"):
        main(["--debug", "report"])
    with pytest.raises(ValueError, match="name='../x': allowed letters"):
        main(["--debug", "report", "--summaries", "x.json", "--name", "../x"])
    with pytest.raises(ValueError, match="resamples=10"):
        main(["--debug", "report", "--summaries", "x.json", "--resamples", "10"])
    with pytest.raises(FileNotFoundError, match="summaries="):
        main(["--debug", "report", "--summaries", str(tmp_path / "x.json")])
    with pytest.raises(ValueError, match="no finished episodes"):
        report(write_folder(tmp_path / "empty", SUITE, {}))


def test_committed_pages_are_what_their_summaries_give(tmp_path):
    """Every docs/results/NAME.md is byte for byte the page NAME.json writes (none committed:
    the round trip above covers the same path on a temporary folder)."""
    for summaries in sorted(DOCS.glob("*.json")):
        regenerate(summaries, tmp_path)
        name = summaries.stem
        assert (tmp_path / f"{name}.md").read_bytes() == (DOCS / f"{name}.md").read_bytes(), name
        assert (DOCS / name / "miou_curves.png").is_file(), name
