"""The shelf task: registration, scene determinism and statistics, instance sizes, settling,
config errors."""

import gc
import math
import weakref

import gymnasium as gym
import numpy as np
import pytest
import torch

import mem_maniskill  # noqa: F401
from mem_maniskill.envs import skills
from mem_maniskill.envs.catalogue import CATALOGUE, NUM_CLASSES, object_class
from mem_maniskill.envs.config import SceneDistribution, ShelfTaskConfig
from mem_maniskill.envs.layout import Placement, coverage, footprints_overlap, sample_layout


def test_env_id_registered_with_episode_limit():
    assert gym.spec("MEM-Shelf-v1").max_episode_steps == 200
    assert NUM_CLASSES == 15 and len({c.name for c in CATALOGUE}) == 14


def test_layouts_deterministic_cluttered_and_front_biased():
    cfg = ShelfTaskConfig.default()
    large_y, small_y = [], []
    for seed in range(12):
        a = sample_layout(np.random.RandomState(seed), cfg.shelf, cfg.scene)
        if seed < 3:  # the same seed, the same layout (sampling takes a while: a few seeds)
            assert sample_layout(np.random.RandomState(seed), cfg.shelf, cfg.scene) == a
        assert 15 <= len(a) <= 30
        assert 0.35 - 0.02 <= coverage(a, cfg.shelf) <= 0.40 + 1e-9
        assert all(1 <= p.label <= 14 for p in a)
        for i in range(len(a)):
            for j in range(i):
                assert not footprints_overlap(a[i], a[j], 0.0)
        for p in a:
            (large_y if p.cls.is_large else small_y).append(p.y)
    assert np.mean(large_y) < np.mean(small_y) - 0.05
    assert sample_layout(np.random.RandomState(0), cfg.shelf, cfg.scene) != sample_layout(
        np.random.RandomState(1), cfg.shelf, cfg.scene
    )


def test_scene_is_deterministic_per_seed(shelf_env):
    u = shelf_env.unwrapped
    shelf_env.reset(seed=11)
    a = u.scene_objects()
    shelf_env.reset(seed=12)
    b = u.scene_objects()
    shelf_env.reset(seed=11)
    c = u.scene_objects()
    assert a == c and a != b
    assert 15 <= len(a) <= 30


def test_a_kept_layout_is_the_one_drawn_afresh(shelf_env, monkeypatch):
    """Rebuilding a scene reuses its layout; the same seed drawn again after the layout was
    dropped (a memo of one) gives the same placements."""
    from mem_maniskill.envs import shelf_env as module

    u = shelf_env.unwrapped
    shelf_env.reset(seed=11)
    kept = list(u.shelf_scene.layouts[0])
    monkeypatch.setattr(module, "_LAYOUT_MEMO", 1)
    shelf_env.reset(seed=12)  # drops seed 11's layout
    assert list(u._layout_memo) == [12]
    shelf_env.reset(seed=11)
    assert u.shelf_scene.layouts[0] == kept


def test_object_poses_and_slots_read_as_the_actors_give_them(shelf_env):
    """The env's fast read of the object poses is ManiSkill's `Actor.pose`, value for value;
    the active slots are the layout's."""
    u = shelf_env.unwrapped
    shelf_env.reset(seed=3)
    skills.drive(u, u.agent.robot.get_qpos())  # the poses after a control step of physics
    actors = torch.stack([a.pose.raw_pose for a in u.shelf_scene.objects], dim=1)
    assert torch.equal(u._object_raw_poses(), actors)
    active = u.shelf_scene.active_mask()
    assert active.shape == actors.shape[:2] and int(active.sum()) == len(u.shelf_scene.layouts[0])
    assert active[0, : len(u.shelf_scene.layouts[0])].all()


def test_settled_objects_rest_upright_on_the_board_without_overlap(shelf_env):
    u = shelf_env.unwrapped
    shelf_env.reset(seed=5)
    info = u.evaluate()
    assert int(info["num_fallen"][0]) == 0
    objs = u.scene_objects()
    placed = []
    for o in objs:
        assert o["position"][2] > -2e-3, o  # not sunk into the board
        scale = u.shelf_scene.layouts[0][len(placed)].scale
        placed.append(Placement(o["class_id"], *o["position"][:2], o["yaw"], scale))
    for i in range(len(placed)):
        for j in range(i):
            assert not footprints_overlap(placed[i], placed[j], -1e-3), (objs[i], objs[j])
    # Objects barely move while settling (placed at rest, 1 mm above the board).
    layout = u.shelf_scene.layouts[0]
    for o, p in zip(objs, layout):
        assert math.hypot(o["position"][0] - p.x, o["position"][1] - p.y) < 0.01


def test_instance_sizes_vary_within_the_ranges_and_repeat_per_seed():
    cfg = ShelfTaskConfig.default()
    (xy_lo, xy_hi), (z_lo, z_hi) = cfg.scene.scale_xy, cfg.scene.scale_z
    by_class: dict[int, set] = {}
    for seed in range(6):
        a = sample_layout(np.random.RandomState(seed), cfg.shelf, cfg.scene)
        assert [p.scale for p in a] == [
            p.scale for p in sample_layout(np.random.RandomState(seed), cfg.shelf, cfg.scene)
        ]
        for p in a:
            sx, sy, sz = p.scale
            assert xy_lo <= sx <= xy_hi and xy_lo <= sy <= xy_hi and z_lo <= sz <= z_hi
            assert p.shape.name == p.cls.name and p.shape.label == p.label
            assert p.shape.height == pytest.approx(p.cls.height * sz)
            base, scaled = p.cls.parts[0], p.shape.parts[0]
            if base.kind == "box":
                assert scaled.size == pytest.approx(
                    (base.size[0] * sx, base.size[1] * sy, base.size[2] * sz)
                )
            else:  # cylinders stay round
                assert (
                    scaled.size[0]
                    == scaled.size[1]
                    == pytest.approx(base.size[0] * math.sqrt(sx * sy))
                )
            by_class.setdefault(p.label, set()).add(p.shape.footprint)
    # Instances of one class differ in size.
    assert all(len(sizes) > 1 for sizes in by_class.values() if len(sizes) > 1)
    assert sum(len(sizes) > 1 for sizes in by_class.values()) >= 10


def test_the_heap_is_frozen_once_and_old_scenes_are_still_freed(shelf_env):
    """A scene reset's garbage collection scans only what was made since the first scene
    (the heap is frozen then), and the scenes built afterwards are still collected."""
    u = shelf_env.unwrapped
    shelf_env.reset(seed=4)
    frozen = gc.get_freeze_count()
    assert frozen > 100_000  # torch, SAPIEN, ManiSkill and the first scene
    old = weakref.ref(u.scene)
    shelf_env.reset(seed=5)
    shelf_env.reset(seed=6)
    assert old() is None
    assert gc.get_freeze_count() == frozen  # once per process


def test_a_hand_made_scale_builds_an_actor_of_that_size(shelf_env):
    from sapien.physx import PhysxRigidDynamicComponent

    from mem_maniskill.mapping.grid import GridSpec
    from mem_maniskill.mapping.ground_truth import Primitives, ground_truth

    box = object_class("cracker_box")  # 0.160 x 0.060 x 0.210
    scale = (1.2, 0.8, 0.9)
    u = shelf_env.unwrapped
    shelf_env.reset(
        seed=0,
        options={"layout": [Placement(box.label, 0.0, 0.85, 0.0, scale)], "reconfigure": True},
    )
    want = (0.192, 0.048, 0.189)
    body = u.shelf_scene.objects[0]._objs[0].find_component_by_type(PhysxRigidDynamicComponent)
    (shape,) = body.get_collision_shapes()
    assert 2 * shape.half_size == pytest.approx(want, abs=1e-6)
    prims = u.object_primitives()
    assert prims["size"][0].tolist() == pytest.approx(want, abs=1e-6)
    assert u.scene_objects()[0]["size"] == pytest.approx([0.192, 0.048, 0.189], abs=1e-4)
    # The exact ground truth has the scaled extents (5 mm voxels, the box settled upright).
    grid = GridSpec.preset("paper", u.task_config.shelf.interior_min)
    occ = ground_truth(Primitives(**prims), grid).occupancy
    extent = [
        float(occ.any(dim=d).any(dim=e).sum()) * grid.voxel_size
        for d, e in ((1, 1), (0, 1), (0, 0))
    ]
    assert extent == pytest.approx(want, abs=2 * grid.voxel_size)
    with pytest.raises(ValueError, match="Placement.scale"):
        Placement(box.label, 0.0, 0.85, 0.0, (1.0, 0.0, 1.0))


def test_the_front_half_rule_keeps_large_items_in_front():
    cfg = ShelfTaskConfig.default()
    cfg.scene.large_front_half = True
    middle = cfg.shelf.front_y + cfg.shelf.depth / 2
    for seed in range(4):
        for p in sample_layout(np.random.RandomState(seed), cfg.shelf, cfg.scene):
            if p.cls.is_large:
                assert p.y < middle


@pytest.mark.parametrize(
    "text, key",
    [
        ("min_hidden_objects: -1", "scene.min_hidden_objects"),
        ("min_hidden_objects: four", "scene.min_hidden_objects"),
        ("min_hidden_objects: 3.5", "scene.min_hidden_objects"),
        ("front_bias: high", "scene.front_bias"),
        ("large_front_half: 'yes'", "scene.large_front_half"),
        ("scale_xy: [1.2, 0.8]", "scene.scale_xy"),
        ("scale_z: [0.9]", "scene.scale_z"),
        ("scale_z: [0.9, 1.2]", "scene.scale_z"),  # the tallest item would not fit
    ],
)
def test_scene_yaml_errors_name_the_key(tmp_path, text, key):
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"scene:\n  {text}\n")
    with pytest.raises(ValueError, match=key):
        ShelfTaskConfig.from_yaml(bad)


def test_config_errors_name_the_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("scene:\n  min_objectz: 3\n")
    with pytest.raises(ValueError, match="scene.min_objectz"):
        ShelfTaskConfig.from_yaml(bad)
    with pytest.raises(ValueError, match="min_objects"):
        SceneDistribution(min_objects=10, max_objects=5).validate()
    with pytest.raises(ValueError, match="split"):
        ShelfTaskConfig().splits.range("dev")
    with pytest.raises(ValueError, match="unknown object class"):
        object_class("banana")
    cfg = ShelfTaskConfig.default()
    assert cfg.splits.range("test").start == 200_000 and cfg.camera.fov_y_deg == 58.0


def test_sparse_diagnostic_task_differs_only_in_its_scene_distribution():
    from mem_maniskill.envs.config import tasks_dir

    sparse = ShelfTaskConfig.from_yaml(tasks_dir() / "shelf_sparse.yaml").validate()
    default = ShelfTaskConfig.default()
    assert sparse.shelf == default.shelf and sparse.camera == default.camera
    for seed in range(6):
        a = sample_layout(np.random.RandomState(seed), sparse.shelf, sparse.scene)
        assert 10 <= len(a) <= 20
        assert 0.22 - 0.02 <= coverage(a, sparse.shelf) <= 0.27 + 1e-9


def test_contact_material_and_fail_thresholds_come_from_the_task_config():
    from dataclasses import replace

    import sapien

    from mem_maniskill.envs.shelf_env import make_shelf_env

    task = ShelfTaskConfig.default()
    task = replace(task, physics=replace(task.physics, static_friction=0.8, tip_deg=20.0))
    env = make_shelf_env(obs_mode="none", task_config=task)
    try:
        env.reset(seed=3)
        u = env.unwrapped
        assert u.shelf_scene.material.static_friction == pytest.approx(0.8)
        assert u.shelf_scene.material.dynamic_friction == pytest.approx(0.5)
        assert not u.object_events()[1].any() and not bool(u.evaluate()["fail"][0])
        # Tilt object 0 by 30 deg about x: tipped under a 20 deg threshold, not under 45.
        obj = u.shelf_scene.objects[0]
        p = obj.pose.raw_pose[0, :3].tolist()
        half = math.radians(30) / 2
        obj.set_pose(sapien.Pose(p=p, q=[math.cos(half), math.sin(half), 0.0, 0.0]))
        fell, tipped = u.object_events()
        assert bool(tipped[0, 0]) and not fell[0].any() and bool(u.evaluate()["fail"][0])
        u.task_config.physics.tip_deg = 45.0
        assert not u.object_events()[1].any()
    finally:
        env.close()


CAN_AGAINST_BOX = (  # val scene 100014's gelatin box and soup can near the right wall
    Placement(
        3,
        0.28796714645,
        1.03835304513,
        -2.88565629224,
        (1.04037642741, 0.93618429953, 0.99914025513),
    ),
    Placement(
        6,
        0.35626769520,
        0.97962456881,
        -1.34573308551,
        (0.85798609118, 0.93084580930, 0.97009299072),
    ),
)


def test_a_can_against_a_box_settles_and_collides_as_a_convex_prism():
    """SAPIEN's primitive cylinder collision segfaults the process on this contact; the cans
    collide as convex meshes (a child process, so that a crash fails the test, not pytest)."""
    import subprocess
    import sys

    code = f"""
import torch
from sapien.physx import PhysxCollisionShapeConvexMesh, PhysxRigidDynamicComponent
from mem_maniskill.envs.layout import Placement
from mem_maniskill.envs.shelf_env import make_shelf_env
env = make_shelf_env(obs_mode="none")
env.reset(seed=0, options={{"layout": {list(CAN_AGAINST_BOX)!r}, "reconfigure": True}})
u = env.unwrapped
body = u.shelf_scene.objects[1]._objs[0].find_component_by_type(PhysxRigidDynamicComponent)
(shape,) = body.get_collision_shapes()
assert isinstance(shape, PhysxCollisionShapeConvexMesh), type(shape)
z = u.object_primitives()["pose"][:2, 2, 2]  # the objects' up axes stay up
assert bool((z > 0.99).all()), z
print("settled")
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and "settled" in done.stdout, done.stderr[-2000:]
