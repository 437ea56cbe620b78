"""`mem eval-push-model --data`: the rows from a real push dataset, with and without the views
after each push, and its inputs checked first."""

from pathlib import Path

import pytest

from mem_maniskill.cnabu.generate import GenerateConfig, generate
from mem_maniskill.eval.push_eval import PRIVILEGED_ROWS, ROWS, EvalPushConfig, eval_push_model
from mem_maniskill.mapping.post_push import PostPushGate


@pytest.mark.slow  # a scene's views, two pushes and the views after them: a minute or two
def test_rows_from_a_push_dataset(tmp_path):
    data = tmp_path / "push"
    generate(
        GenerateConfig(
            split="test", scenes=1, views=3, pushes=2, post_views=2, out=data, workers=1,
            max_tries=20, camera_width=160, camera_height=120,
        )
    )  # fmt: skip
    res = eval_push_model(EvalPushConfig(data=data))
    assert res["pushes"] == 2 and res["data"] == str(data)
    assert res["rows"] == [r for row in ROWS for r in (row, f"{row}+views")]
    for row in res["rows"]:
        assert 0 < res[row]["occ_miou"] <= 1 and 0 <= res[row]["sem_ece"] <= 1
    # The views after a push improve every post-push map; the gated one is no worse than
    # the map left as it was.
    for row in ROWS:
        assert res[f"{row}+views"]["occ_miou"] > res[row]["occ_miou"]
    assert res["gated"]["occ_miou"] >= res["prior"]["occ_miou"]
    # Without softening the gated map is more confident: its views change it less.
    hard = eval_push_model(EvalPushConfig(data=data, gate=PostPushGate(soften=0.0)))
    assert hard["gated"]["occ_miou"] == pytest.approx(res["gated"]["occ_miou"], abs=1e-4)
    assert hard["gated"]["occ_ece"] != res["gated"]["occ_ece"]


def test_live_rows_include_the_privileged_bounds():
    """A live val scene, one real push: the rows, then the two privileged ones; carried by
    the true motions, the rollout's objects beat the map left as it was and come close to
    the oracle."""
    res = eval_push_model(
        EvalPushConfig(seeds="100003", views=3, camera_width=160, camera_height=120)
    )
    assert res["pushes"] == 1 and res["rows"] == [*ROWS, *PRIVILEGED_ROWS]
    oracle, motions, prior = res["oracle"], res["oracle_motions"], res["prior"]
    assert motions["sem_miou"] > prior["sem_miou"] and motions["occ_miou"] > prior["occ_miou"]
    assert motions["sem_miou"] > oracle["sem_miou"] - 0.05


def test_inputs_are_checked_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="data=.*not a dataset folder"):
        eval_push_model(EvalPushConfig(data=Path(tmp_path / "none")))
    with pytest.raises(ValueError, match="gate.low=0.2, high=1.5: need 0 <= low < high"):
        eval_push_model(EvalPushConfig(gate=PostPushGate(high=1.5)))
    with pytest.raises(ValueError, match="pushes=0"):
        eval_push_model(EvalPushConfig(pushes=0))
    with pytest.raises(ValueError, match="match_reach=0.0: must be > 0"):
        eval_push_model(EvalPushConfig(match_reach=0.0))
    with pytest.raises(ValueError, match="task=.*: live scenes only"):
        eval_push_model(EvalPushConfig(data=tmp_path, task=tmp_path / "shelf.yaml"))
