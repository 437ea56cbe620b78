"""ManiSkill tasks of mem-maniskill (MEM-Shelf-v1): scene, objects, UR5 agent, skills.

SAPIEN's renderer needs `XDG_RUNTIME_DIR`; it is set here (if unset) before any env module
imports SAPIEN. `MEMShelfEnv` is imported on first use so that the configs below stay cheap.
"""

import os as _os

_os.environ.setdefault("XDG_RUNTIME_DIR", f"/tmp/xdg-{_os.getuid()}")
_os.makedirs(_os.environ["XDG_RUNTIME_DIR"], mode=0o700, exist_ok=True)

__all__ = ["MEMShelfEnv"]


def __getattr__(name: str):
    if name == "MEMShelfEnv":
        from mem_maniskill.envs.shelf_env import MEMShelfEnv

        return MEMShelfEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
