"""The oracle post-push belief on a real scene after a real push: the map moved by the true
object motions is no worse against the scene after the push than the map before it, and
the objects the push left alone keep their cells exactly."""

import torch

from mem_maniskill.cnabu.inference import load_observation_updater
from mem_maniskill.cnabu.views import ViewSequence, observed_views
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.envs.privileged import (
    PrivilegedPushConfig,
    map_object_motions,
    oracle_post_push_belief,
    privileged_push,
    scene_parts,
)
from mem_maniskill.envs.rollout import map_boxes
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.ground_truth import Primitives, ground_truth
from mem_maniskill.mapping.metrics import map_metrics
from mem_maniskill.mapping.post_push import (
    moved_instances,
    object_motions,
    select_parts,
    true_motion_belief,
)

SEED = 200003  # a hard test scene


def test_oracle_post_push_belief_follows_the_true_motions(shelf_env):
    u = shelf_env.unwrapped
    shelf_env.reset(seed=SEED)
    updater = load_observation_updater()
    grid = updater.grid
    belief = Belief.prior(grid, NUM_CLASSES)
    for _, ev in observed_views(u, SEED, ViewSequence(views=3), grid):
        belief = updater.update(belief, ev)
    before = scene_parts(u)
    res = privileged_push(u, PrivilegedPushConfig().rng(SEED), 30)
    assert res is not None and float(res.displacement.max()) > 0.02
    truth = u.scene_ground_truth(grid)
    oracle = oracle_post_push_belief(u, belief, grid, before)
    m_pre, m_oracle = map_metrics(belief, truth), map_metrics(oracle, truth)
    assert m_oracle["occ_miou"] >= m_pre["occ_miou"] - 0.005
    assert m_oracle["sem_miou"] >= m_pre["sem_miou"] - 0.005

    moved = moved_instances(before, object_motions(before, scene_parts(u)), grid.voxel_size / 2)
    assert moved  # the pushed object at least
    still = ~torch.isin(before.instance, torch.tensor(moved))
    cells = ground_truth(select_parts(before, still), grid).occupancy
    assert cells.sum() > 500  # most of the scene stayed
    assert torch.equal(oracle.alpha[0][cells], belief.alpha[0][cells])
    assert torch.equal(oracle.beta[0][cells], belief.beta[0][cells])
    columns = cells.any(-1)
    assert torch.equal(oracle.lam[0][:, columns], belief.lam[0][:, columns])

    # On the exact pre-push map the oracle is nearly the scene after the push (rasterising
    # at 1 cm is all it loses), far above the map left as it was.
    exact = Belief.prior(grid, NUM_CLASSES)
    gt0 = ground_truth(before, grid)
    exact.alpha[0] = torch.where(gt0.occupancy, 50.0, 1.0)
    exact.beta[0] = torch.where(gt0.occupancy, 1.0, 50.0)
    exact.lam[0].scatter_(0, gt0.semantics[None], 100.0)
    moved_exact = map_metrics(oracle_post_push_belief(u, exact, grid, before), truth)
    left = map_metrics(exact, truth)
    assert moved_exact["occ_miou"] > 0.95 and moved_exact["sem_miou"] > 0.93
    assert moved_exact["occ_miou"] > left["occ_miou"] + 0.01

    # The map's own objects (the rollout's boxes) carried by the true motions of the objects
    # they stand for: on the exact map nearly the oracle; a box whose label no object near it
    # has keeps its place.
    boxes = map_boxes(exact, grid)
    truth_motions = object_motions(before, scene_parts(u))
    motions = map_object_motions(boxes, before, truth_motions, reach=0.08)
    carried = map_metrics(true_motion_belief(exact, grid, boxes, motions), truth)
    assert carried["occ_miou"] > moved_exact["occ_miou"] - 0.02
    assert carried["sem_miou"] > moved_exact["sem_miou"] - 0.03
    assert carried["sem_miou"] > left["sem_miou"] + 0.01
    turned = (motions[boxes.instance] - torch.eye(4)).abs().amax(dim=(1, 2)) > 1e-4
    assert 1 <= int(turned.sum()) <= len(moved)
    stray = Primitives(boxes.kind[:1], boxes.pose[:1], boxes.size[:1], boxes.label[:1] * 0 + 99,
                       boxes.instance[:1])  # fmt: skip
    assert torch.equal(map_object_motions(stray, before, truth_motions, 0.08)[1], torch.eye(4))
