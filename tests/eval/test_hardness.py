"""Scene hardness on hand-made layouts: a wall of tall boxes hides what stands behind it, an
open scene hides nothing; the scan refuses bad input and caches of other settings."""

import json

import pytest

from mem_maniskill.envs.catalogue import object_class
from mem_maniskill.envs.layout import Placement
from mem_maniskill.eval.hardness import SceneHardness, hard_seeds, scene_hardness

CEREAL = object_class("cereal_box").label  # 0.19 wide, 0.24 tall
TUNA = object_class("tuna_can").label  # 0.085 across, 0.033 tall


def test_tall_boxes_in_front_hide_a_small_can_behind_them(shelf_env):
    # Four tall boxes (scaled 1.04 wide) fill the front row wall to wall, a tuna can stands
    # at the back wall behind them.
    wall = [Placement(CEREAL, x, 0.75, 0.0, (1.04, 1.0, 1.0)) for x in (-0.3, -0.1, 0.1, 0.3)]
    hidden = scene_hardness(shelf_env, 0, layout=wall + [Placement(TUNA, 0.0, 1.03, 0.0)])
    assert hidden.hidden_objects == 1 and hidden.num_objects == 5
    assert not hidden.hard  # 1 < min_hidden_objects (4)
    assert 0.05 < hidden.hidden_fraction < 0.3  # the can's cells among all object cells
    # The can alone, in the open: nothing hidden (the fast verdict's upper bound is 0 already).
    can = [Placement(TUNA, 0.0, 0.9, 0.0)]
    open_scene = scene_hardness(shelf_env, 0, layout=can, verdict_only=True)
    assert open_scene == SceneHardness(0, 0.0, 0, 1, False)


def test_scan_refuses_bad_input_and_other_settings(tmp_path):
    with pytest.raises(ValueError, match="n=0"):
        hard_seeds("test", 0)
    with pytest.raises(ValueError, match="split"):
        hard_seeds("dev", 1)
    cache = tmp_path / "hard.json"
    # (a recorded task reads with the defaults for what it lacks: this one differs in a field)
    other = {"task": {"scene": {"min_objects": 3}}, "grid": "coarse"}
    cache.write_text(json.dumps({"settings": other, "scenes": {}}))
    with pytest.raises(ValueError, match="other settings"):
        hard_seeds("test", 1, cache=cache)
