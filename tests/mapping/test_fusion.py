"""Fusion on synthetic frames: a camera looking at a known box, depth by exact ray casting."""

import math

import pytest
import torch

from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import FusionConfig, fuse, update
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
