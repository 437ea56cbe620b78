"""Shared fixtures: one real MEM-Shelf-v1 env (SAPIEN CPU physics, lavapipe rendering) at a
low camera resolution with the same field of view, reused across tests for speed."""

import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def shelf_env():
    from mem_maniskill.envs.shelf_env import make_shelf_env

    env = make_shelf_env(camera_width=160, camera_height=120)
    env.reset(seed=3)
    yield env
    env.close()
