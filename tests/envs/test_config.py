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
