"""mem-maniskill: manipulation-enhanced semantic mapping of cluttered shelves (ManiSkill3).

Importing the package registers the env IDs: `gym.make("MEM-Shelf-v1")`,
`gym.make("MEM-ShelfNBV-v1")`.
"""

import os as _os

_os.environ.setdefault("XDG_RUNTIME_DIR", f"/tmp/xdg-{_os.getuid()}")
_os.makedirs(_os.environ["XDG_RUNTIME_DIR"], mode=0o700, exist_ok=True)

from mem_maniskill import envs  # noqa: E402,F401  (registers the environments)
from mem_maniskill.rl import nbv_env  # noqa: E402,F401  (registers MEM-ShelfNBV-v1)

__version__ = "0.1.0"
