"""Layering kept by tests: the simulator-free layers import neither SAPIEN nor ManiSkill, and
importing the package registers the env IDs without loading the simulator."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SIMULATOR = ("sapien", "mani_skill")


def _loaded_after(code: str) -> set[str]:
    """Top-level simulator modules in sys.modules after running `code` in a fresh interpreter."""
    probe = f"{code}\nimport sys\nprint(sorted({{m.split('.')[0] for m in sys.modules}}))"
    out = subprocess.run(
        [sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    return set(eval(out.strip().splitlines()[-1])) & set(SIMULATOR)


@pytest.mark.parametrize(
    "code",
    [
        "import mem_maniskill.mapping",
        "import pkgutil, importlib, mem_maniskill.mapping as m\n"
        "for i in pkgutil.iter_modules(m.__path__):\n"
        "    importlib.import_module(f'{m.__name__}.{i.name}')",
        "import mem_maniskill.cnabu.networks",
        "import mem_maniskill.envs.config",
    ],
)
def test_simulator_free_imports(code):
    assert _loaded_after(code) == set()


def test_import_registers_env_ids_lazily():
    code = (
        "import gymnasium as gym, mem_maniskill\n"
        "assert set(mem_maniskill.ENV_IDS) <= set(gym.registry), mem_maniskill.ENV_IDS"
    )
    assert _loaded_after(code) == set()
