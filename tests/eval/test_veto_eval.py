"""`mem eval-veto`: real episodes, push candidates of both samplers judged by every rule and
executed from the same state; the results file resumes and refuses other settings."""

import pytest

import mem_maniskill.eval.veto_eval as veto_eval
from mem_maniskill.eval.veto_eval import SAMPLERS, EvalVetoConfig, veto_scores
from mem_maniskill.fileio import read_json


def test_every_candidate_is_judged_by_every_rule_then_executed(tmp_path, monkeypatch):
    cfg = EvalVetoConfig(
        seeds="100002", views=3, every=3, margins=(0.0, 0.04), members=(1, 2),
        out=tmp_path / "veto.json",
    )  # fmt: skip
    result = veto_eval.eval_veto(cfg)
    pushes = result["scenes"]["100002"]
    assert len(pushes) >= 2 and {p["sampler"] for p in pushes} <= set(SAMPLERS)
    assert {p["view"] for p in pushes} == {3}
    for p in pushes:
        v = p["verdicts"]
        assert list(v) == cfg.rules() and p["fell"] in (True, False, None)
        # More rollouts and a wider margin only ever veto more.
        assert v["members=2,margin=0"] >= v["members=1,margin=0"]
        assert v["members=1,margin=0.04"] >= v["members=1,margin=0"]
        assert 0.04 <= p["push"]["length"] <= 0.25 and len(p["push"]["start"]) == 2
    executed = sum(p["fell"] is not None for p in pushes)
    for row in result["rules"].values():
        a = row["all"]
        assert a["falls"] + a["others"] == executed
        assert a["vetoed_falls"] <= a["falls"] and a["vetoed_others"] <= a["others"]
        assert sum(row[s]["others"] for s in SAMPLERS) == a["others"]
    assert read_json(cfg.out) == result

    # A rerun finds the scene done; other settings are refused before any work.
    def fail(*args):
        raise AssertionError("a finished scene ran again")

    monkeypatch.setattr(veto_eval, "_scene", fail)
    assert veto_eval.eval_veto(cfg)["scenes"] == result["scenes"]
    with pytest.raises(ValueError, match="other settings"):
        veto_eval.eval_veto(EvalVetoConfig(seeds="100002", views=4, every=3, out=cfg.out))


def test_scores_count_per_sampler_and_leave_out_pushes_not_executed():
    rule = "members=1,margin=0"
    scenes = {
        "1": [
            dict(sampler="informed", fell=True, verdicts={rule: True}),
            dict(sampler="informed", fell=False, verdicts={rule: True}),
            dict(sampler="random", fell=False, verdicts={rule: False}),
            dict(sampler="random", fell=None, verdicts={rule: True}),
        ]
    }
    row = veto_scores(scenes)[rule]
    assert row["all"] == dict(
        falls=1, vetoed_falls=1, recall=1.0, others=2, vetoed_others=1, false_veto=0.5
    )
    assert row["random"]["falls"] == 0 and row["random"]["recall"] is None


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (dict(every=5, views=3), "every=5"),
        (dict(margins=(0.2,)), "margins: veto_margin=0.2"),
        (dict(members=(9,)), "members: veto_members=9"),
        (dict(seeds="1,1"), r"seeds: \[1\] listed more than once"),
    ],
)
def test_bad_settings_name_the_field(change, match):
    with pytest.raises(ValueError, match=match):
        EvalVetoConfig(**change).validate()
