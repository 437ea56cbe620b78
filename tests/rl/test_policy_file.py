"""Policy files: a SAC agent as tensors plus a JSON header, rebuilt from the header and read
with `weights_only=True`; the shipped policies act as they did when trained."""

import json
import zipfile

import pytest
import torch

from mem_maniskill.cnabu.inference import WEIGHTS_DIR
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.rl.observation import History, NBVObsConfig, observation
from mem_maniskill.rl.policy import NBVPolicy, load_sac, read_policy, save_policy, untrained_sac

SHIPPED_ACTIONS = {
    # Deterministic actions on the prior belief's observation, measured on each file when it
    # shipped: a change to how a policy file is read or rebuilt that moves them fails here.
    "nbv_sac.zip": [0.015454, -0.896935, 0.986679, -0.093346, -0.969101, 0.691462],
    "nbv_sac_privileged.zip": [-0.600968, 0.336007, 0.945044, 0.204436, 0.715023, 0.633018],
}


def _prior_observation() -> dict[str, torch.Tensor]:
    grid = GridSpec.preset("coarse", ShelfGeometry().interior_min)
    history = History.empty(1, grid.shape[:2], 4, "cpu")
    return observation(Belief.prior(grid, NUM_CLASSES), history, NBVObsConfig())


@pytest.mark.parametrize("name", sorted(SHIPPED_ACTIONS))
def test_the_shipped_policies_act_as_trained(name):
    path = WEIGHTS_DIR / name
    with zipfile.ZipFile(path) as z:
        assert "data" not in z.namelist()  # no pickled settings ship
        assert json.loads(z.read("header.json"))["format"] == 1
    action = NBVPolicy(load_sac(path)).act(_prior_observation())[0]
    assert torch.allclose(action, torch.tensor(SHIPPED_ACTIONS[name]), atol=1e-5)


def test_a_policy_file_rebuilds_the_agent(tmp_path):
    agent = untrained_sac(10, seed=0)
    with torch.no_grad():
        agent.log_ent_coef.fill_(-2.0)
    agent.num_timesteps = 123
    save_policy(agent, tmp_path / "policy.zip")
    loaded = load_sac(tmp_path / "policy.zip")
    obs = _prior_observation()
    assert torch.equal(NBVPolicy(loaded).act(obs), NBVPolicy(agent).act(obs))
    for a, b in zip(loaded.critic_target.parameters(), agent.critic_target.parameters()):
        assert torch.equal(a, b)
    assert float(loaded.log_ent_coef.detach()) == -2.0 and loaded.num_timesteps == 123
    assert read_policy(tmp_path / "policy.zip").header.n_updates == 0
    header = tmp_path / "bad.zip"
    with zipfile.ZipFile(tmp_path / "policy.zip") as src, zipfile.ZipFile(header, "w") as z:
        for n in src.namelist():
            z.writestr(n, b'{"format": 7}' if n == "header.json" else src.read(n))
    with pytest.raises(ValueError, match="bad.zip: .*format 7, this package reads format 1"):
        load_sac(header)
