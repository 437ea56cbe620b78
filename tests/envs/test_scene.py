"""The shelf task: registration, scene determinism and statistics, settling, config errors."""

import math

import gymnasium as gym
import numpy as np
import pytest

import mem_maniskill  # noqa: F401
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
        b = sample_layout(np.random.RandomState(seed), cfg.shelf, cfg.scene)
        assert a == b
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


def test_settled_objects_rest_upright_on_the_board_without_overlap(shelf_env):
    u = shelf_env.unwrapped
    shelf_env.reset(seed=5)
    info = u.evaluate()
    assert int(info["num_fallen"][0]) == 0
    objs = u.scene_objects()
    placed = []
    for o in objs:
        assert o["position"][2] > -2e-3, o  # not sunk into the board
        placed.append(Placement(o["class_id"], o["position"][0], o["position"][1], o["yaw"]))
    for i in range(len(placed)):
        for j in range(i):
            assert not footprints_overlap(placed[i], placed[j], -1e-3), (objs[i], objs[j])
    # Objects barely move while settling (placed at rest, 1 mm above the board).
    layout = u.shelf_scene.layouts[0]
    for o, p in zip(objs, layout):
        assert math.hypot(o["position"][0] - p.x, o["position"][1] - p.y) < 0.01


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
