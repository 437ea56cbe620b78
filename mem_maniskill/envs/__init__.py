"""ManiSkill tasks of mem-maniskill; importing registers the env IDs (MEM-Shelf-v1)."""

from mem_maniskill.envs.shelf_env import MEMShelfEnv

__all__ = ["MEMShelfEnv"]
