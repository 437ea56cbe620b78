"""mem-maniskill: manipulation-enhanced semantic mapping of cluttered shelves (ManiSkill3).

Importing the package registers the env IDs with gymnasium (`gym.make("MEM-Shelf-v1")`,
`gym.make("MEM-ShelfNBV-v1")`) without importing SAPIEN or ManiSkill: the env module loads at
the first `gym.make`, so the simulator-free layers (`mapping`, `cnabu.networks`) stay
importable without a simulator.
"""

from mem_maniskill.registration import ENV_IDS, register_envs

register_envs()

__version__ = "0.1.0"
__all__ = ["ENV_IDS", "__version__"]
