"""Physical pushes: a hand-built scene, the pushed box moves by about the push length, its
neighbour stays; pushes into walls and bad inputs are refused."""

import pytest
import torch

from mem_maniskill.envs.catalogue import object_class
from mem_maniskill.envs.layout import Placement

BOX = object_class("cracker_box").label
CAN = object_class("tomato_soup_can").label


@pytest.fixture
def two_objects(shelf_env):
    layout = [Placement(BOX, 0.0, 0.80, 0.0), Placement(CAN, 0.25, 0.95, 0.0)]
    shelf_env.reset(seed=0, options={"layout": layout, "reconfigure": True})
    return shelf_env.unwrapped


def test_push_moves_the_box_and_not_its_neighbour(two_objects):
    u = two_objects
    before = torch.tensor([o["position"] for o in u.scene_objects()])
    # The box's front face is at y = 0.77; start 3 cm before it, push 12 cm along +y.
    res = u.execute_push([0.0, 0.74], [0.0, 1.0], 0.12)[0]
    assert res.feasible and res.executed, res.reason
    after = torch.tensor([o["position"] for o in u.scene_objects()])
    moved = after - before
    assert 0.06 < float(moved[0, 1]) < 0.11  # 12 cm stroke minus the 3 cm gap, some slip
    assert abs(float(moved[0, 0])) < 0.02
    assert float(moved[1, :2].norm()) < 0.005
    assert not res.collision and res.fell == [] and res.tipped == []
    assert res.displacement[0] == pytest.approx(float(moved[0, :2].norm()), abs=1e-3)
    assert res.swept["start"] == pytest.approx([0.0, 0.74]) and res.swept["end"] == pytest.approx(
        [0.0, 0.86]
    )
    # The arm left the shelf: its pusher is back in front of the front edge.
    tip = u._planner.kin["push_tip"].end_pose(u.agent.robot.get_qpos())[0, :3, 3]
    assert float(tip[1]) < u.task_config.shelf.front_y


def test_push_into_a_wall_is_infeasible(two_objects):
    u = two_objects
    plan = u.plan_push([-0.30, 0.74], [-1.0, 0.0], 0.20)
    assert not plan.feasible and plan.reason.startswith("collision:left_wall")
    q0 = u.agent.robot.get_qpos().clone()
    res = u.execute_push([-0.30, 0.74], [-1.0, 0.0], 0.20)[0]
    assert not res.executed and torch.allclose(u.agent.robot.get_qpos(), q0)


def test_blocked_approach_is_reported(two_objects):
    # Reaching the back of the box means entering through it.
    plan = two_objects.plan_push([0.0, 0.86], [0.0, -1.0], 0.05)
    assert not plan.feasible and plan.reason.startswith("approach_blocked")


def test_bad_push_inputs_raise(two_objects):
    u = two_objects
    with pytest.raises(ValueError, match="length"):
        u.plan_push([0.0, 0.74], [0.0, 1.0], 0.5)
    with pytest.raises(ValueError, match="direction"):
        u.plan_push([0.0, 0.74], [0.0, 0.0], 0.1)
    with pytest.raises(ValueError, match="start"):
        u.plan_push([float("nan"), 0.74], [0.0, 1.0], 0.1)
    with pytest.raises(ValueError, match="layout"):
        u.reset(options={"layout": [Placement(BOX, 2.0, 0.8, 0.0)], "reconfigure": True})
