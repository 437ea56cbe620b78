"""Step records: steps.jsonl lines written before the record was typed read back, and a
record writes the same line again (keys and their order)."""

import json

import pytest

from mem_maniskill.planning.pushes import Push
from mem_maniskill.planning.records import PushEvents, StepRecord

# Two lines of a steps.jsonl written by `mem run` before StepRecord existed.
VIEW = (
    '{"step": 1, "kind": "view", "position": [0.1702, 0.4834, 0.1933], "target": [0.24, 0.9, '
    '0.08], "view_index": 203, "view_tries": 1, "vig_nbv": 368.34, "vig_best_view": null, '
    '"vig_push": [], "push_candidates": 0, "occ_miou": 0.62402, "sem_miou": 0.34669, '
    '"sem_miou_gt": 0.34669, "occ_ece": 0.04188, "sem_ece": 0.3398, "certainty": 0.51286, '
    '"displacement_m": 0.0, "events": {}, "view_selection_s": 6.1674, "push_selection_s": '
    '0.1083, "iteration_s": 76.4793}'
)
PUSH = (
    '{"step": 2, "kind": "push", "push": {"start": [0.3526, 0.6661], "direction": [-0.5, '
    '0.866], "length": 0.0654}, "vig_nbv": 485.999, "vig_best_view": 558.563, "vig_push": '
    '[561.011], "push_candidates": 1, "occ_miou": 0.61701, "sem_miou": 0.33534, '
    '"sem_miou_gt": 0.33534, "occ_ece": 0.03897, "sem_ece": 0.34202, "certainty": 0.49237, '
    '"displacement_m": 0.0211, "events": {"executed": true, "moved_m": 0.0211, "fell": [], '
    '"tipped": [], "reason": "ok"}, "view_selection_s": 18.289, "push_selection_s": 10.1779, '
    '"iteration_s": 30.7415}'
)


@pytest.mark.parametrize("line", [VIEW, PUSH])
def test_old_lines_read_and_write_back_unchanged(line):
    rec = StepRecord.from_json(json.loads(line))
    assert json.dumps(rec.to_json()) == line


def test_fields_of_a_push_record():
    rec = StepRecord.from_json(json.loads(PUSH))
    assert rec.push == Push((0.3526, 0.6661), (-0.5, 0.866), 0.0654)
    assert rec.events == PushEvents(True, 0.0211, [], [], "ok") and not rec.events.collision
    assert rec.sem_miou == 0.33534 and rec.position is None
    view = StepRecord.from_json(json.loads(VIEW))
    assert view.events is None and view.view_index == 203 and view.vig_best_view is None


def test_unscored_records_have_no_metric_keys_and_bad_records_are_refused():
    rec = StepRecord.from_json(json.loads(VIEW))
    rec.occ_miou = rec.sem_miou = rec.sem_miou_gt = rec.occ_ece = rec.sem_ece = None
    line = rec.to_json()
    assert "occ_miou" not in line and StepRecord.from_json(line) == rec
    with pytest.raises(ValueError, match=r"missing keys \['vig_nbv'"):
        StepRecord.from_json({"step": 1, "kind": "push", "push": json.loads(PUSH)["push"]})
    with pytest.raises(ValueError, match="kind='turn'"):
        StepRecord.from_json(json.loads(VIEW) | {"kind": "turn"})
    with pytest.raises(ValueError, match="a push record needs `push`"):
        StepRecord.from_json(json.loads(VIEW) | {"kind": "push"})
