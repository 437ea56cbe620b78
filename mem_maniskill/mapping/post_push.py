"""The map across a push: what the belief becomes once a push has been executed.

Two ways, both arrays in and arrays out:

- `gated_belief`: the post-push belief keeps the pre-push belief wherever the push can have
  changed nothing (outside `affected_columns`: the tool's swept region and what the rigid
  prediction moves, dilated by a margin), takes a push prediction inside it weighted by
  P(changed), and softens the evidence it takes from the prediction, so that the views after
  the push overwrite what the push may have moved instead of arguing with a confident guess.
- `true_motion_belief`: privileged analysis. Each object's cells (from its exact pre-push
  geometry) move by that object's true rigid motion (`object_motions`, from the part poses
  before and after the push); the cells an object left become the free template
  (`push_prior.free_template`). It bounds what a perfect push model would give and is never
  a default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal, get_args

import torch
import torch.nn.functional as F

from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.fusion import Evidence
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.ground_truth import Primitives, ground_truth
from mem_maniskill.mapping.push_prior import RigidPushConfig, free_template
from mem_maniskill.mapping.topdown import object_instances, top_down_maps

PostPushBelief = Literal["model", "gated", "rollout", "oracle"]
"""The map after an executed push: the push model's prediction as it is ("model"), the gated
prediction (`gated_belief`), the push simulated on the map's own objects ("rollout",
`envs.rollout`), or the sim's true object motions ("oracle", privileged analysis)."""
POST_PUSH_BELIEFS: tuple[str, ...] = get_args(PostPushBelief)
GateSource = Literal["model", "rigid"]
GATE_SOURCES: tuple[str, ...] = get_args(GateSource)


@dataclass(frozen=True)
class PostPushGate:
    """The gated post-push belief (`gated_belief`). The defaults are the best of 54 settings
    on 80 validation pushes by the map after the views that follow a push (`mem
    eval-push-model --data`), among those whose post-push semantic ECE is no worse than the
    unchanged map's."""

    source: GateSource = "rigid"
    """The prediction taken inside the affected region: `rigid_push`'s or the push CNABU's
    (P(changed) is the push CNABU's either way)."""
    margin: int = 5
    """Cells the affected region (swept region + what the rigid prediction moves) grows by."""
    low: float = 0.2
    """Inside the region the prediction's weight rises from 0 at P(changed) = low ..."""
    high: float = 0.6
    """... to 1 at P(changed) = high (the rest of the weight stays on the pre-push belief)."""
    soften: float = 0.9
    """The evidence (alpha - 1, beta - 1, lam - 1) is scaled by 1 - soften x the prediction's
    weight: where the push surely changed a cell, only 1 - soften of the predicted evidence is
    kept (the labels stay; the next views decide), where it surely did not, all of the
    pre-push evidence. (Softening where P(changed) is middling instead recovered less in
    the views after a push on the validation pushes.)"""

    def validate(self, prefix: str = "post_push_gate.") -> None:
        if self.source not in GATE_SOURCES:
            raise ValueError(f"{prefix}source={self.source!r}: allowed {', '.join(GATE_SOURCES)}")
        if self.margin < 0:
            raise ValueError(f"{prefix}margin={self.margin}: must be >= 0")
        if not 0.0 <= self.low < self.high <= 1.0:
            raise ValueError(f"{prefix}low={self.low}, high={self.high}: need 0 <= low < high <= 1")
        if not 0.0 <= self.soften <= 1.0:
            raise ValueError(f"{prefix}soften={self.soften}: allowed [0, 1]")


def changed_columns(before: Belief, after: Belief) -> torch.Tensor:
    """[B, X, Y] bool: the columns in which any Beta or Dirichlet parameter differs."""
    return (
        (after.alpha != before.alpha).any(-1)
        | (after.beta != before.beta).any(-1)
        | (after.lam != before.lam).any(1)
    )


def affected_columns(
    before: Belief, rigid: Belief, swept: torch.Tensor, margin: int
) -> torch.Tensor:
    """[B, X, Y] bool: the columns a push can change. `rigid`: `rigid_push` of `before`;
    `swept` [B, X, Y]: the tool's swept cells. Both grown by `margin` cells."""
    moved = changed_columns(before, rigid) | swept.to(before.alpha.device)
    if margin == 0:
        return moved
    k = 2 * margin + 1
    return F.max_pool2d(moved[:, None].float(), k, stride=1, padding=margin)[:, 0] > 0


def gated_belief(
    before: Belief,
    predicted: Belief,
    p_changed: torch.Tensor,
    affected: torch.Tensor,
    gate: PostPushGate,
) -> Belief:
    """The post-push belief of `gate`: `before` outside `affected` [B, X, Y] exactly; inside
    it `before` moved toward `predicted` by the weight of P(changed) [B, X, Y], its evidence
    softened by that weight. Batched over B (push candidates)."""
    p = p_changed.clamp(0, 1)
    w = ((p - gate.low) / (gate.high - gate.low)).clamp(0, 1) * affected.to(p.dtype)
    keep = 1 - gate.soften * w

    def column(pre: torch.Tensor, new: torch.Tensor, wt: torch.Tensor, k: torch.Tensor):
        return 1 + (pre + wt * (new - pre) - 1) * k

    w3, k3 = w[..., None], keep[..., None]
    return Belief(
        column(before.alpha, predicted.alpha, w3, k3),
        column(before.beta, predicted.beta, w3, k3),
        column(before.lam, predicted.lam, w[:, None], keep[:, None]),
    )


def object_motions(before: Primitives, after: Primitives) -> torch.Tensor:
    """[N + 1, 4, 4] the world-frame rigid motion of each object (row = instance id, row 0
    the identity) that takes its parts' poses `before` to `after` (the same scene's parts, in
    the same order)."""
    if not torch.equal(before.instance.cpu(), after.instance.cpu()):
        raise ValueError("after: parts must be those of `before`, in the same order")
    n = int(before.instance.max()) if len(before) else 0
    out = torch.eye(4, dtype=torch.float64).repeat(n + 1, 1, 1)
    if len(before):
        pose0, pose1 = before.pose.double().cpu(), after.pose.double().cpu()
        out[before.instance.cpu()] = pose1 @ torch.linalg.inv(pose0)
    return out.float()


def moved_instances(before: Primitives, motions: torch.Tensor, tolerance: float) -> list[int]:
    """Instance ids of the objects some corner of whose parts moves more than `tolerance` (m)."""
    if not len(before):
        return []
    signs = torch.tensor(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=torch.float32
    )
    pose, half = before.pose.float().cpu(), before.size.float().cpu() / 2
    corners = (signs * half[:, None]) @ pose[:, :3, :3].transpose(1, 2) + pose[:, None, :3, 3]
    m = motions[before.instance.cpu()]
    moved = corners @ m[:, :3, :3].transpose(1, 2) + m[:, None, :3, 3]
    shift = (moved - corners).norm(dim=-1).amax(dim=1)
    return sorted({int(k) for k in before.instance.cpu()[shift > tolerance]})


def select_parts(prims: Primitives, mask: torch.Tensor) -> Primitives:
    """The parts where `mask` [P] is true."""
    return Primitives(*(getattr(prims, f.name)[mask] for f in fields(Primitives)))


@dataclass
class _Carried:
    """Where one moved object's cells go: target and source indices, 3-D and 2-D."""

    dst3: tuple[torch.Tensor, ...]
    src3: tuple[torch.Tensor, ...]
    dst2: tuple[torch.Tensor, ...]
    src2: tuple[torch.Tensor, ...]


def _carry(
    own: torch.Tensor,
    cells: torch.Tensor,
    still: torch.Tensor,
    motion: torch.Tensor,
    grid: GridSpec,
) -> _Carried:
    """Each target voxel (cell) whose preimage under `motion` is one of the object's voxels
    `own` [X, Y, Z] (columns `cells` [X, Y]), none of them an unmoved object's (`still`)."""
    dev = own.device
    inv = torch.linalg.inv(motion.double()).float().to(dev)
    centres = grid.centers(dev)
    back = centres @ inv[:3, :3].T + inv[:3, 3]
    idx, inside = grid.world_to_index(back)
    idx = torch.minimum(idx.clamp(min=0), torch.tensor(grid.shape, device=dev) - 1)
    hit = inside & own[idx[..., 0], idx[..., 1], idx[..., 2]] & ~still
    # Columns at the object's mean height: their (x, y) preimage carries the 2-D cells.
    flat = centres[:, :, 0].clone()
    flat[..., 2] = centres[own][:, 2].mean()
    back2 = flat @ inv[:3, :3].T + inv[:3, 3]
    idx2, inside2 = grid.world_to_index(back2)
    idx2 = torch.minimum(idx2.clamp(min=0), torch.tensor(grid.shape, device=dev) - 1)
    origin = torch.tensor(grid.origin[:2], device=dev)
    span = torch.tensor(grid.extent[:2], device=dev)
    in_xy = ((back2[..., :2] >= origin) & (back2[..., :2] < origin + span)).all(-1)
    hit2 = in_xy & cells[idx2[..., 0], idx2[..., 1]] & ~still.any(-1)
    return _Carried(
        torch.nonzero(hit, as_tuple=True),
        tuple(idx[hit].unbind(-1)),
        torch.nonzero(hit2, as_tuple=True),
        tuple(idx2[hit2][:, :2].unbind(-1)),
    )


def _vacated_column(
    belief: Belief, i: int, cfg: RigidPushConfig | None, maps: dict | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """What a cell an object left becomes in batch element `i`: the free template
    (`push_prior.free_template`), or the uniform prior where the map has none."""
    t = free_template(belief, i, cfg, maps)
    if t is not None:
        return t
    return (
        torch.ones_like(belief.alpha[i, 0, 0]),
        torch.ones_like(belief.beta[i, 0, 0]),
        torch.ones_like(belief.lam[i, :, 0, 0]),
    )


def true_motion_belief(
    belief: Belief,
    grid: GridSpec,
    before: Primitives,
    motions: torch.Tensor,
    cfg: RigidPushConfig | None = None,
) -> Belief:
    """Privileged: `belief` with each moved object's voxels (Beta) and top-down cells
    (Dirichlet), taken from its exact geometry `before` the push, carried by its true rigid
    motion (`object_motions`); the cells it left become the free template (the prior where
    the map has none), the objects that did not move keep their cells exactly, and what a
    motion carries off the grid is dropped. Every batch element gets the same motions."""
    moved = moved_instances(before, motions, grid.voxel_size / 2)
    out = belief.clone()
    if not moved:
        return out
    dev = belief.alpha.device
    inst = before.instance.to(before.pose.device)
    gone = torch.isin(inst, torch.tensor(moved, device=inst.device))
    still = ground_truth(select_parts(before, ~gone), grid).occupancy.to(dev)
    vacated3 = torch.zeros(grid.shape, dtype=torch.bool, device=dev)
    vacated2 = torch.zeros(grid.shape[:2], dtype=torch.bool, device=dev)
    carried = []
    for k in moved:
        own = ground_truth(select_parts(before, inst == k), grid).occupancy.to(dev) & ~still
        if not own.any():
            continue  # too small for the grid
        cells = own.any(-1) & ~still.any(-1)
        vacated3 |= own
        vacated2 |= cells
        carried.append(_carry(own, cells, still, motions[k], grid))
    for i in range(belief.alpha.shape[0]):
        t = _vacated_column(belief, i, cfg)
        out.alpha[i] = torch.where(vacated3, t[0], out.alpha[i])
        out.beta[i] = torch.where(vacated3, t[1], out.beta[i])
        out.lam[i] = torch.where(vacated2, t[2][:, None, None], out.lam[i])
    for c in carried:
        out.alpha[(slice(None), *c.dst3)] = belief.alpha[(slice(None), *c.src3)]
        out.beta[(slice(None), *c.dst3)] = belief.beta[(slice(None), *c.src3)]
        lam_dst = (slice(None), slice(None), *c.dst2)
        out.lam[lam_dst] = belief.lam[(slice(None), slice(None), *c.src2)]
    return out


@dataclass(frozen=True)
class PostPushTrack:
    """Tracking the pushed objects in the frame taken after a push (`tracked_belief`): each
    object of the pre-push map near the push is moved by the planar rigid motion (along and
    across the stroke, and a yaw) that best explains that frame, or kept where it stood."""

    enabled: bool = False
    """Track (False: the post-push belief as `post_push_belief` makes it)."""
    behind: int = 1
    """Hypotheses start this many cells behind the object's place, against the stroke ..."""
    beyond: int = 3
    """... and end this many cells past the stroke's length along it."""
    lateral: int = 3
    """Cells across the stroke, either side."""
    yaw_deg: tuple[float, ...] = (-30.0, -15.0, 0.0, 15.0, 30.0)
    """Yaws about the object's centre that are tried (deg)."""
    semantic_weight: float = 2.0
    """Weight of a column whose seen label agrees (+) or disagrees (-) with the object's."""
    min_gain: float = 10.0
    """A move must explain the frame by this much more than staying put (score units:
    voxels)."""
    min_seen: int = 20
    """Observed voxels and columns at the chosen place below which the object is left to
    the post-push belief (the frame did not see it)."""

    def validate(self, prefix: str = "post_push_track.") -> None:
        for name in ("behind", "beyond", "lateral", "min_seen"):
            if getattr(self, name) < 0:
                raise ValueError(f"{prefix}{name}={getattr(self, name)}: must be >= 0")
        if not self.yaw_deg or 0.0 not in self.yaw_deg:
            raise ValueError(f"{prefix}yaw_deg={self.yaw_deg}: must contain 0")
        if self.semantic_weight < 0 or self.min_gain < 0:
            raise ValueError(f"{prefix}semantic_weight, min_gain: must be >= 0")


@dataclass(frozen=True)
class TrackedObject:
    """What tracking decided for one object of the pre-push map."""

    cells: int
    """Its columns in the pre-push map."""
    shift: tuple[float, float, float]
    """The chosen motion: along and across the stroke (m) and yaw (deg); zeros: stayed."""
    seen: int
    """Observed voxels and columns at the chosen place."""
    tracked: bool
    """False: not seen enough, left to the post-push belief."""


def _hypotheses(
    cfg: PostPushTrack, length_cells: float, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """[H] along (cells), across (cells), yaw (rad) of every hypothesis; index 0 is staying."""
    along = torch.arange(-cfg.behind, int(math.ceil(length_cells)) + cfg.beyond + 1)
    across = torch.arange(-cfg.lateral, cfg.lateral + 1)
    yaw = torch.tensor([math.radians(y) for y in cfg.yaw_deg])
    a, c, w = torch.meshgrid(along.float(), across.float(), yaw, indexing="ij")
    a, c, w = a.flatten(), c.flatten(), w.flatten()
    stay = ((a == 0) & (c == 0) & (w == 0)).nonzero()[0, 0]
    order = torch.cat([stay[None], torch.arange(len(a))[torch.arange(len(a)) != stay]])
    return a[order].to(device), c[order].to(device), w[order].to(device)


def _moved(
    ij: torch.Tensor, centre: torch.Tensor, t: torch.Tensor, yaw: torch.Tensor, inverse: bool
) -> torch.Tensor:
    """[H, N, 2] long: cells `ij` [N, 2] (float) under each motion (t [H, 2] cells, yaw [H]
    about `centre` [2]) or, with `inverse`, under its inverse."""
    c, s = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]
    if inverse:
        s = -s
        r = ij[None] - centre - t[:, None]
    else:
        r = ij[None] - centre
    x = c * r[..., 0] - s * r[..., 1]
    y = s * r[..., 0] + c * r[..., 1]
    out = torch.stack([x, y], -1) + centre
    if not inverse:
        out = out + t[:, None]
    return torch.round(out).long()


def _on_grid(ij: torch.Tensor, shape: torch.Tensor) -> tuple[torch.Tensor, tuple]:
    """Cells `ij` [..., 2]: the mask of those on the (x, y) grid `shape` [2], and their
    indices clamped onto it (read them only where the mask holds)."""
    inside = ((ij >= 0) & (ij < shape)).all(-1)
    return inside, (ij[..., 0].clamp(0, shape[0] - 1), ij[..., 1].clamp(0, shape[1] - 1))


def _score(
    own: torch.Tensor,
    cells: torch.Tensor,
    label: int,
    evidence: Evidence,
    motions: tuple[torch.Tensor, torch.Tensor],
    cfg: PostPushTrack,
) -> tuple[torch.Tensor, torch.Tensor]:
    """[H] how well each motion of an object (voxels `own` [X, Y, Z], columns `cells` [X, Y])
    explains the frame's evidence, and [H] how much of it the frame saw there."""
    t, yaw = motions
    occ, free, sem = evidence.occupied[0], evidence.free[0], evidence.semantic[0]
    shape = torch.tensor(own.shape[:2], device=own.device)
    vox = own.nonzero()  # [N, 3]
    xy, z = vox[:, :2].float(), vox[:, 2]
    centre = cells.nonzero().float().mean(0)
    # Where the motion takes the object: seen occupied supports it, seen free refutes it.
    inside, (dx, dy) = _on_grid(_moved(xy, centre, t, yaw, inverse=False), shape)
    o, f = occ[dx, dy, z] & inside, free[dx, dy, z] & inside
    support = (o.float() - f.float()).sum(1)
    # Where the object was and no longer is under the motion: seen free says it left.
    inside, (sx, sy) = _on_grid(_moved(xy, centre, t, yaw, inverse=True), shape)
    left = ~(own[sx, sy, z] & inside)
    here = free[vox.unbind(-1)].float() - occ[vox.unbind(-1)].float()
    vacated = (left.float() * here[None]).sum(1)
    # The labels the frame sees on the moved columns.
    inside, (cx, cy) = _on_grid(_moved(cells.nonzero().float(), centre, t, yaw, False), shape)
    seen_label = torch.where(inside, sem[cx, cy], torch.full_like(sem[cx, cy], -1))
    agree = (seen_label == label).float() - ((seen_label >= 0) & (seen_label != label)).float()
    score = support + vacated + cfg.semantic_weight * agree.sum(1)
    seen = (o | f).sum(1) + (seen_label >= 0).sum(1)
    return score, seen


def tracked_belief(
    before: Belief,
    base: Belief,
    evidence: Evidence,
    push: tuple[tuple[float, float], tuple[float, float], float],
    grid: GridSpec,
    cfg: PostPushTrack,
    rigid: RigidPushConfig | None = None,
) -> tuple[Belief, list[TrackedObject]]:
    """The post-push map `base` (one batch element) corrected by tracking: each object of the
    pre-push map `before` (a connected region of one label, `topdown.object_instances`)
    whose columns `base` changed is placed where the frame after the push (`evidence`, not
    yet fused) puts it: its pre-push columns moved by the best planar rigid motion of the
    push `(start, direction, length)`'s frame, the cells it left free, or its pre-push
    columns kept where the best is staying. Objects the frame did not see keep `base`."""
    rigid = rigid or RigidPushConfig()
    dev = before.alpha.device
    maps = top_down_maps(before)
    inst = torch.from_numpy(
        object_instances(maps, rigid.occupied_threshold, rigid.min_instance_cells)
    ).to(dev)
    changed = changed_columns(before, base)[0]
    occupied = before.occupancy_prob()[0] > rigid.occupied_threshold
    labels = torch.from_numpy(maps["labels"]).to(dev)
    d = torch.tensor(push[1], dtype=torch.float32, device=dev)
    perp = torch.stack([-d[1], d[0]])
    along, across, yaw = _hypotheses(cfg, push[2] / grid.voxel_size, dev)
    t = along[:, None] * d + across[:, None] * perp
    report, writes = [], []
    for k in inst[changed].unique().tolist():
        if k == 0:
            continue
        cells = inst == k
        own = occupied & cells[..., None]
        if not own.any():
            continue
        label = int(labels[cells][0])
        score, seen = _score(own, cells, label, evidence, (t, yaw), cfg)
        best = int(score.argmax())
        if score[best] - score[0] < cfg.min_gain:
            best = 0
        ok = int(seen[best]) >= cfg.min_seen
        shift = (
            round(float(along[best]) * grid.voxel_size, 3),
            round(float(across[best]) * grid.voxel_size, 3),
            round(math.degrees(float(yaw[best])), 1),
        )
        report.append(TrackedObject(int(cells.sum()), shift, int(seen[best]), ok))
        if ok:
            writes.append((cells, t[best : best + 1], yaw[best : best + 1]))
    return _write_tracked(before, base, writes, _vacated_column(before, 0, rigid, maps)), report


def _write_tracked(before: Belief, base: Belief, writes, vacated) -> Belief:
    """`base` with every tracked object's cells first `vacated` (alpha, beta, lam of a free
    column), then its pre-push columns written where its motion takes them."""
    out = base.clone()
    for cells, _, _ in writes:
        out.alpha[0][cells], out.beta[0][cells] = vacated[0], vacated[1]
        out.lam[0][:, cells] = vacated[2][:, None]
    x, y = before.alpha.shape[1:3]
    shape = torch.tensor([x, y], device=before.alpha.device)
    # Every target cell whose preimage is one of the object's cells (no holes on yaw).
    every = torch.cartesian_prod(torch.arange(x), torch.arange(y)).to(before.alpha.device)
    for cells, t, yaw in writes:
        centre = cells.nonzero().float().mean(0)
        pre = _moved(every.float(), centre, t, yaw, inverse=True)[0]
        inside, clamped = _on_grid(pre, shape)
        ok = inside & cells[clamped]
        dst, pre = every[ok], pre[ok]
        out.alpha[0][dst[:, 0], dst[:, 1]] = before.alpha[0][pre[:, 0], pre[:, 1]]
        out.beta[0][dst[:, 0], dst[:, 1]] = before.beta[0][pre[:, 0], pre[:, 1]]
        out.lam[0][:, dst[:, 0], dst[:, 1]] = before.lam[0][:, pre[:, 0], pre[:, 1]]
    return out
