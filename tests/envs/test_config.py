"""Task YAML validation: every field's type and range is checked at load, naming the key."""

import pytest

from mem_maniskill.envs.config import ShelfTaskConfig, tasks_dir


@pytest.mark.parametrize(
    ("yaml_text", "message"),
    [
        ("camera:\n  width: wide\n", r"camera\.width='wide': expected an integer"),
        ("scene:\n  min_objects: 15.7\n", r"scene\.min_objects=15\.7: expected an integer"),
        ("shelf:\n  width: -0.8\n", r"shelf\.width=-0\.8: must be > 0"),
        ("scene:\n  max_attempts: 0\n", r"scene\.max_attempts=0: must be >= 1"),
        ("scene:\n  coverage: [0.3]\n", r"scene\.coverage=\[0\.3\]: expected a list of 2"),
        ("scene:\n  coverage: [0.3, high]\n", r"scene\.coverage\[1\]='high': expected a number"),
        ("camera:\n  near: true\n", r"camera\.near=True: expected a number"),
        ("camera:\n  height: -48\n", r"camera\.width/height=640x-48: allowed 8\.\.4096"),
        ("shelf: 3\n", r"shelf: expected a mapping"),
        ("physics:\n  tip_deg: 90\n", r"physics\.tip_deg=90\.0: allowed \(0, 90\)"),
        ("physics:\n  static_friction: 0.2\n", r"physics\.static_friction=0\.2"),
        ("physics:\n  fall_depth: -1\n", r"physics\.fall_depth=-1\.0: must be > 0"),
        ("shelf:\n  views:\n    rows: 0\n", r"shelf\.views\.rows=0, cols=10: must be >= 1"),
        ("shelf:\n  views:\n    heights: [0.2, 0.1]\n", r"shelf\.views\.heights=\(0\.2, 0\.1\)"),
        ("shelf:\n  views:\n    arc: 40\n", r"unknown key\(s\) \['shelf\.views\.arc'\]"),
    ],
)
def test_bad_task_yaml_is_refused_at_load_naming_the_key(tmp_path, yaml_text, message):
    path = tmp_path / "task.yaml"
    path.write_text(yaml_text)
    with pytest.raises(ValueError, match=message):
        ShelfTaskConfig.from_yaml(path)


def test_shipped_task_specs_load_with_their_types():
    for path in sorted(tasks_dir().glob("shelf*.yaml")):
        cfg = ShelfTaskConfig.from_yaml(path)
        assert isinstance(cfg.scene.min_objects, int) and isinstance(cfg.shelf.width, float)
        assert isinstance(cfg.scene.coverage, tuple) and len(cfg.scene.coverage) == 2


def test_world_numbers_are_read_from_the_task_spec(tmp_path):
    """The fixed view set, the contact material and the fail thresholds come from the YAML."""
    from mem_maniskill.geometry.views import fixed_views

    default = ShelfTaskConfig.default()
    pos, tgt = fixed_views(default.shelf)
    assert pos.shape == (300, 3) and tgt.shape == (300, 3)
    assert float(pos[:, 2].min()) == pytest.approx(default.shelf.board_z + 0.06)
    path = tmp_path / "task.yaml"
    path.write_text(
        "shelf:\n  views:\n    rows: 2\n    cols: 3\n    heights: [0.1, 0.2]\n"
        "physics:\n  static_friction: 0.9\n  tip_deg: 30.0\n"
    )
    cfg = ShelfTaskConfig.from_yaml(path)
    pos, tgt = fixed_views(cfg.shelf)
    assert pos.shape == (2 * 3 * 3, 3)
    assert sorted({round(float(z), 4) for z in pos[:, 2]}) == [0.1, 0.2]
    assert cfg.physics.static_friction == 0.9 and cfg.physics.tip_deg == 30.0
    assert cfg.physics.dynamic_friction == 0.5  # the rest at the defaults
