"""Fusion on synthetic frames: a camera looking at a known box, depth by exact ray casting."""

import itertools
import math

import pytest
import torch

from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import (
    FusionConfig,
    free_space,
    fuse,
    occupied_voxels,
    surface_points,
    update,
)
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import BOX, Primitives, ground_truth
from mem_maniskill.mapping.observation import Observation

GRID = GridSpec((-0.4, 0.7, 0.0), 0.01, (80, 40, 26))
BOX_CENTER = torch.tensor([0.05, 0.9, 0.06])
BOX_SIZE = torch.tensor([0.10, 0.06, 0.12])


def _camera(position, target, w=160, h=120, fov_deg=58.0):
    """OpenCV camera-to-world looking from position at target, and intrinsics."""
    p, t = torch.tensor(position), torch.tensor(target)
    z = (t - p) / (t - p).norm()
    x = torch.cross(z, torch.tensor([0.0, 0.0, 1.0]), dim=0)
    x = x / x.norm()
    y = torch.cross(z, x, dim=0)
    pose = torch.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, p
    f = h / 2 / math.tan(math.radians(fov_deg) / 2)
    k = torch.tensor([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])
    return pose, k


def _render_box(pose, k, w=160, h=120):
    """Exact depth and labels of the box (label 3) on a board (z = 0, label 0)."""
    v, u = torch.meshgrid(torch.arange(h).float(), torch.arange(w).float(), indexing="ij")
    dirs_cam = torch.stack(
        [(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], torch.ones_like(u)], -1
    )
    dirs = dirs_cam @ pose[:3, :3].T
    origin = pose[:3, 3]
    lo, hi = BOX_CENTER - BOX_SIZE / 2, BOX_CENTER + BOX_SIZE / 2
    with torch.no_grad():
        inv = 1.0 / torch.where(dirs.abs() < 1e-9, torch.full_like(dirs, 1e-9), dirs)
        t0, t1 = (lo - origin) * inv, (hi - origin) * inv
        tmin = torch.minimum(t0, t1).max(-1).values
        tmax = torch.maximum(t0, t1).min(-1).values
        box_hit = (tmax >= tmin) & (tmin > 0)
        t_board = -origin[2] / dirs[..., 2]
        board_hit = (dirs[..., 2] < 0) & (t_board > 0)
    t_box = torch.where(box_hit, tmin, torch.inf)
    t_brd = torch.where(board_hit, t_board, torch.inf)
    t = torch.minimum(t_box, t_brd)
    depth = torch.where(torch.isfinite(t), t, torch.zeros_like(t))  # z-depth: dirs_cam z = 1
    labels = torch.where(t_box <= t_brd, 3, 0)
    return depth, labels


def _obs(position, target):
    pose, k = _camera(position, target)
    depth, labels = _render_box(pose, k)
    return Observation(depth[None], labels[None], k[None], pose[None])


def _gt():
    pose = torch.eye(4)
    pose[:3, 3] = BOX_CENTER
    prims = Primitives(
        torch.tensor([BOX]), pose[None], BOX_SIZE[None], torch.tensor([3]), torch.tensor([1])
    )
    return ground_truth(prims, GRID)


VIEWS = [
    ((0.0, 0.45, 0.2), (0.05, 0.9, 0.05)),
    ((0.3, 0.5, 0.15), (0.0, 0.9, 0.05)),
    ((-0.3, 0.5, 0.25), (0.1, 0.9, 0.0)),
]


def _dilate(mask, r=1):
    m = mask.float()[None, None]
    return torch.nn.functional.max_pool3d(m, 2 * r + 1, 1, r)[0, 0] > 0


def test_known_box_lands_in_its_voxels():
    gt = _gt()
    ev = fuse(_obs(*VIEWS[0]), GRID)
    occ = ev.occupied[0]
    assert occ.sum() > 50
    precision = (occ & _dilate(gt.occupancy)).sum() / occ.sum()
    assert precision >= 0.99
    # Only the faces towards the camera are seen: the front (low y) and the top.
    c = GRID.index_to_world(torch.nonzero(occ))
    front = BOX_CENTER[1] - BOX_SIZE[1] / 2
    top = BOX_CENTER[2] + BOX_SIZE[2] / 2
    near_face = ((c[:, 1] - front).abs() <= GRID.voxel_size) | (
        (c[:, 2] - top).abs() <= GRID.voxel_size
    )
    assert bool(near_face.all())


def test_free_space_carving_never_enters_the_box():
    gt = _gt()
    inner = ~_dilate(~gt.occupancy)  # occupied voxels more than one voxel inside the object
    for view in VIEWS:
        ev = fuse(_obs(*view), GRID)
        assert not (ev.free[0] & inner).any()
        assert not (ev.free[0] & ev.occupied[0]).any()
    # In front of the box along the optical axis, space is carved.
    ix = int((BOX_CENTER[0] - GRID.origin[0]) / GRID.voxel_size)
    iz = int((BOX_CENTER[2] - GRID.origin[2]) / GRID.voxel_size)
    assert ev.free[0, ix, 2:10, iz].any()


def test_semantics_see_box_from_above_and_board_as_background():
    ev = fuse(_obs(*VIEWS[0]), GRID)
    gt = _gt()
    sem = ev.semantic[0]
    seen_box, box = sem == 3, gt.semantics == 3
    assert seen_box.sum() > 10
    # Every box label lies in a box cell or its one-cell rim: the box's faces sit on cell
    # boundaries, where a surface point falls on either side by float rounding (which
    # differs between torch releases).
    rim = _dilate(box[..., None])[..., 0]
    assert bool(rim[seen_box].all())
    assert seen_box[box].float().mean() > 0.4  # the top, seen at a grazing angle
    assert (sem == 0).sum() > 100  # board cells in front of the box


OFF_GRID = GridSpec((-0.4037, 0.7023, 0.0011), 0.01, (80, 40, 26))
"""GRID shifted so that the box's faces do not lie on voxel boundaries."""


def _reference(obs, cfg, grid=OFF_GRID):
    """The sensor model computed plainly in float64 for one frame: (occupied, free) voxels,
    and where either decision lies within float32 rounding of its boundary (a tie)."""
    pose, k = obs.cam_to_world[0].double(), obs.intrinsics[0].double()
    depth = obs.depth[0].double()
    h, w = depth.shape
    valid = (depth > cfg.near) & (depth < cfg.far)
    # Occupied: the voxels that object points fall in.
    v, u = torch.meshgrid(torch.arange(h).double(), torch.arange(w).double(), indexing="ij")
    cam = torch.stack([(u - k[0, 2]) / k[0, 0] * depth, (v - k[1, 2]) / k[1, 1] * depth, depth], -1)
    q = (
        (cam @ pose[:3, :3].T + pose[:3, 3]) - torch.tensor(grid.origin).double()
    ) / grid.voxel_size
    idx = q.floor().long()
    hit = valid & (obs.labels[0] > 0) & ((idx >= 0) & (idx < torch.tensor(grid.shape))).all(-1)
    occupied = torch.zeros(grid.shape, dtype=torch.bool)
    occupied[tuple(idx[hit].T)] = True
    occ_tie = torch.zeros(grid.shape, dtype=torch.bool)  # both sides of a face a point is on
    sides = [
        (q + torch.tensor(d).double()).floor().long()
        for d in itertools.product((-1e-4, 1e-4), repeat=3)
    ]
    on_face = hit & torch.stack([(side != idx).any(-1) for side in sides]).any(0)
    for side in sides:
        side = side[on_face].clamp(min=0)
        occ_tie[tuple(torch.minimum(side, torch.tensor(grid.shape) - 1).T)] = True
    # Free: centres that project onto a return and lie before the nearest surface around it.
    c = grid.centers().double().reshape(-1, 3)
    uvz = ((c - pose[:3, 3]) @ pose[:3, :3]) @ k.T
    z = uvz[:, 2]
    pu, pv = uvz[:, 0] / z, uvz[:, 1] / z
    cu, cv = pu.round().clamp(0, w - 1).long(), pv.round().clamp(0, h - 1).long()
    inside = (z > cfg.near) & (pu.round() >= 0) & (pu.round() < w) & (pv.round() >= 0)
    inside &= pv.round() < h
    nearest = -torch.nn.functional.max_pool2d(-torch.where(valid, depth, torch.inf)[None], 3, 1, 1)[
        0
    ]
    limit = nearest[cv, cu] - cfg.free_margin * grid.voxel_size * math.sqrt(3) / 2
    free = inside & valid[cv, cu] & (z < limit)
    tie = ((pu % 1 - 0.5).abs() < 1e-4) | ((pv % 1 - 0.5).abs() < 1e-4)
    tie = (tie | ((z - limit).abs() < 1e-5)) & (z > cfg.near)
    return occupied, occ_tie, free.view(grid.shape), tie.view(grid.shape)


@pytest.mark.parametrize("view", VIEWS)
def test_evidence_is_the_plain_sensor_model_up_to_float_rounding(view):
    """The vectorised phases agree with the plain float64 model voxel for voxel, except
    where a voxel's decision lies within float32 rounding of its boundary."""
    cfg = FusionConfig()
    obs = _obs(*view)
    occupied, occ_tie, free, tie = _reference(obs, cfg)
    ours_occ = occupied_voxels(surface_points(obs, OFF_GRID, cfg), OFF_GRID)[0]
    ours_free = free_space(obs, OFF_GRID, cfg)[0]
    assert occupied.sum() > 50 and free.sum() > 1000
    assert not ((ours_occ ^ occupied) & ~occ_tie).any()
    assert not ((ours_free ^ free) & ~tie).any()
    assert int(occ_tie.sum()) < 0.05 * int(occupied.sum())
    assert int(tie.sum()) < 0.01 * int(free.sum())


def test_update_accumulates_evidence_and_uncertainty_drops():
    belief = Belief.prior(GRID, 15)
    u0 = belief.semantic_uncertainty().mean()
    cfg = FusionConfig()
    for view in VIEWS:
        belief = update(belief, fuse(_obs(*view), GRID, cfg), cfg)
    assert belief.semantic_uncertainty().mean() < u0
    assert float(belief.alpha.min()) >= 1 and float(belief.beta.min()) >= 1
    gt = _gt()
    occ = belief.occupancy_map()[0]
    assert (occ & _dilate(gt.occupancy)).sum() / occ.sum() >= 0.99
    assert belief.semantic_map()[0][gt.semantics == 3].float().eq(3).float().mean() > 0.5


def test_batched_equals_single():
    o1, o2 = _obs(*VIEWS[0]), _obs(*VIEWS[1])
    both = Observation(
        *(
            torch.cat([getattr(o1, n), getattr(o2, n)])
            for n in ("depth", "labels", "intrinsics", "cam_to_world")
        )
    )
    ev = fuse(both, GRID)
    e2 = fuse(o2, GRID)
    assert torch.equal(ev.occupied[1], e2.occupied[0])
    assert torch.equal(ev.free[1], e2.free[0])
    assert torch.equal(ev.semantic[1], e2.semantic[0])


def test_carving_in_slabs_equals_carving_at_once():
    """The slab size (voxels carved at once) changes speed only, also for a batch."""
    o1, o2 = _obs(*VIEWS[0]), _obs(*VIEWS[2])
    both = Observation(
        *(
            torch.cat([getattr(o1, n), getattr(o2, n)])
            for n in ("depth", "labels", "intrinsics", "cam_to_world")
        )
    )
    at_once = free_space(both, GRID, FusionConfig(slab_voxels=10**9))
    for slab in (1, 3 * 40 * 26 * 2, None):
        assert torch.equal(free_space(both, GRID, FusionConfig(slab_voxels=slab)), at_once)
    assert at_once[1].sum() > 1000


def test_bad_inputs_raise_naming_the_field():
    o = _obs(*VIEWS[0])
    with pytest.raises(ValueError, match="depth"):
        Observation(o.depth * float("nan"), o.labels, o.intrinsics, o.cam_to_world)
    with pytest.raises(ValueError, match="cam_to_world"):
        Observation(o.depth, o.labels, o.intrinsics, torch.eye(3)[None])
    with pytest.raises(ValueError, match="labels"):
        fuse(Observation(o.depth, o.labels - 5, o.intrinsics, o.cam_to_world), GRID)
    with pytest.raises(ValueError, match="near"):
        fuse(o, GRID, FusionConfig(near=2.0, far=1.0))
    with pytest.raises(ValueError, match="slab_voxels=0"):
        fuse(o, GRID, FusionConfig(slab_voxels=0))


def test_only_classes_with_evidence_are_shown_and_the_others_go_back_to_the_prior():
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (4, 3, 2))
    b = Belief.prior(grid, 5)
    b.lam[0, 2, 1, 1] = 1.0005  # below the tolerance: no evidence
    b.lam[0, 3, 0, 2] = 1.5
    b.lam[0, 4] = 1.0002
    b.lam[0, 4, 3, 0] = 1.2
    assert b.shown_classes()[0].tolist() == [True, False, False, True, True]
    shown = torch.tensor([[True, True, False, True, False]])
    out = b.with_unshown_classes_at_prior(shown)
    assert torch.equal(out.lam[0, 4], torch.ones(4, 3)) and torch.equal(
        out.lam[0, 2], torch.ones(4, 3)
    )
    assert torch.equal(out.lam[0, :2], b.lam[0, :2]) and float(out.lam[0, 3, 0, 2]) == 1.5
    assert out.alpha is b.alpha and out.beta is b.beta
    assert int(out.semantic_map()[0, 3, 0]) == 0  # a tie of prior-only classes: background
