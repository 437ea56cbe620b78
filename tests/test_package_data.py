"""Package data: `assets/` and `tasks/` resolve through the package, a built wheel carries them
and every module, and the installed wheel makes `MEM-Shelf-v1` from another folder."""

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from mem_maniskill.cnabu.inference import WEIGHTS_DIR
from mem_maniskill.envs.config import tasks_dir
from mem_maniskill.resources import asset_path, data_dir

ROOT = Path(__file__).resolve().parents[1]
DATA_FILES = [
    "tasks/shelf.yaml",
    "tasks/shelf_sparse.yaml",
    "tasks/nbv_sac.yaml",
    "tasks/benchmark/paper.yaml",
    "tasks/benchmark/quick.yaml",
    "tasks/benchmark/paper_values.yaml",
    "tasks/benchmark/informed_25.yaml",
    "tasks/benchmark/val_informed.yaml",
    "tasks/benchmark/val_views.yaml",
    "tasks/benchmark/shipped_25.yaml",
    "tasks/benchmark/val_push.yaml",
    "tasks/benchmark/push_25.yaml",
    "assets/shapes/cylinder.obj",
    "assets/robot/ur5_wrist_overlay.urdf",
    "assets/weights/cnabu_obs.pt",
    "assets/weights/cnabu_obs_push.pt",
    "assets/weights/cnabu_push.pt",
]


def test_every_data_path_resolves_through_the_package():
    assert tasks_dir() == data_dir("tasks") and (tasks_dir() / "shelf.yaml").is_file()
    assert WEIGHTS_DIR == asset_path("weights")
    for rel in DATA_FILES:
        folder, *rest = rel.split("/")
        assert data_dir(folder).joinpath(*rest).is_file(), rel
    with pytest.raises(ValueError, match="name"):
        data_dir("weights")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built from a copy of the source tree (the checkout stays clean)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "mem_maniskill", "assets", "tasks"):
        copy = shutil.copytree if (ROOT / name).is_dir() else shutil.copy
        copy(ROOT / name, src / name)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
        + [str(src), "-w", str(tmp / "dist")],
        check=True,
        capture_output=True,
    )
    (path,) = (tmp / "dist").glob("mem_maniskill-*.whl")
    return path


def test_wheel_carries_the_data_and_every_module(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for rel in DATA_FILES:
        assert f"mem_maniskill/{rel}" in names, rel
    modules = {p.relative_to(ROOT).as_posix() for p in (ROOT / "mem_maniskill").rglob("*.py")}
    missing = modules - names
    assert not missing, f"list their packages in pyproject.toml [tool.setuptools]: {missing}"


def test_installed_wheel_makes_the_env_from_another_folder(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site)]
        + [str(wheel)],
        check=True,
        capture_output=True,
    )
    code = (
        "import gymnasium as gym, mem_maniskill\n"
        "from mem_maniskill.resources import data_dir\n"
        "print(mem_maniskill.__file__, data_dir('tasks'))\n"
        "env = gym.make('MEM-Shelf-v1', obs_mode='state', render_backend='none')\n"
        "obs, info = env.reset(seed=0)\n"
        "print('obs', tuple(obs.shape))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"PYTHONPATH": str(site)}
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr[-2000:]
    module, tasks, *_ = out.stdout.split()
    assert module.startswith(str(site)) and tasks.startswith(str(site))
    assert "obs (1," in out.stdout
