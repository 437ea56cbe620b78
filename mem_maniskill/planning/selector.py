"""Push gain and the view-or-push decision (paper Sec. III-D).

Each push candidate is simulated by the manipulation CNABU (the post-push belief the map
would become: its prediction, gated by default, `PushPredictor`); its gain VIG_push is the
best fixed-set view's VIG on that belief. VIG_nbv, the maximum expected gain of view
planning, is the best fixed-set view's VIG on the current belief. The selector executes the
proposed view when VIG_nbv * Delta_view > VIG_push for every push, else the best push
(whose predicted belief becomes the map). Both gains are the same maximum under
the same ray-casting config, so they are comparable. With a view policy (RL-CNABU-Push),
both gains are instead the VIG of the view the policy picks on the current / predicted
belief (paper Sec. III-D); `SelectorConfig(gains="fixed")` scores them with the fixed set
there too (the policy still proposes the view), a measured alternative to the paper's rule.

Alternatives to the paper's rule, each a `SelectorConfig` field and off by default: the
released code's two-step comparison, push-then-view against view-then-view (`rule`); a
window of the budget in which pushes may be chosen (`push_window`, checked by the mapping
loop); and a fall-risk term that discounts each push's gain by the risk, estimated from the
belief alone, that it makes an object fall or tip (`fall_risk_weight`, `fall_risk`).

The candidates are scored as one batch: one push-CNABU pass for all, and VIG of all
candidates x fixed views over rays cast once (`ViewGains`). `SelectorConfig(batched=False)`
is the per-candidate reference with the same results (float tolerance).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np
import torch

from mem_maniskill.cnabu.inference import PushPredictor
from mem_maniskill.geometry.camera import look_at_pose
from mem_maniskill.geometry.push import PushConfig
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.geometry.views import fixed_views
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.push_prior import RigidPushConfig
from mem_maniskill.mapping.swept import SweptVolume
from mem_maniskill.mapping.topdown import object_instances, top_down_maps
from mem_maniskill.planning.pushes import Push
from mem_maniskill.planning.vig import (
    ViewGains,
    VIGConfig,
    VoxelWeight,
    dense_vig,
    gain_inputs,
    vig,
    visibility,
)

GainViews = Literal["policy", "fixed"]
GAIN_VIEWS: tuple[str, ...] = get_args(GainViews)
SelectionRule = Literal["paper", "two-step"]
SELECTION_RULES: tuple[str, ...] = get_args(SelectionRule)


def _selector_vig() -> VIGConfig:
    return VIGConfig(stride=16)


@dataclass
class SelectorConfig:
    """Action selection between the next-best view and push candidates."""

    delta_view: float = 2.0
    """Delta_view: the view wins unless a push promises more than this times its gain
    (`rule="paper"` only)."""
    vig: VIGConfig = field(default_factory=_selector_vig)
    """Ray casting of VIG_nbv and VIG_push (coarser than view ranking: one pass per push)."""
    push_candidates: int = 3
    """Feasible push candidates evaluated per step."""
    gains: GainViews = "policy"
    """With a view policy (RL-CNABU-Push): "policy", VIG_nbv and VIG_push are the gains of the
    policy's view on the current and the predicted belief (paper); "fixed", both are the best
    fixed-set view's, as in the POMDP methods. Without a policy the fixed set is used."""
    batched: bool = True
    """Predict and score all candidates at once (rays of the fixed views cast once); False:
    one candidate at a time with dense visibility maps, the reference (`mem bench plan`)."""
    rule: SelectionRule = "paper"
    """What the best push's score must reach to be executed. "paper": Delta_view x VIG_nbv.
    "two-step" (the released code's): two actions ahead, push-then-view against
    view-then-view. A push observes nothing, so push-then-view gains VIG_push (the best
    view's gain on the push's predicted belief); view-then-view gains VIG(v1) +
    VIG(v2 | v1 seen) on the current belief, v1 the best fixed-set view and v2 the best
    after it (`ActionSelector.two_view_gain`); the push is executed when its score reaches
    that, with no Delta_view. Both sides are scored on the fixed set, with a view policy
    too (which still proposes the executed view). (The released code also takes any rise
    of the map's semantic entropy off VIG_push; not here: the fall risk is the discount.)"""
    push_window: tuple[float, float] = (0.0, 1.0)
    """(start, end) fractions of the budget in which a push may be chosen: step k (0-based)
    of a budget B may push when start x B <= k < end x B (`in_push_window`; the budget's
    last action is a view whatever the window). (0, 1): every step (the paper's); the
    released code pushes from the 4th action on, about (0.075, 1) at 40 actions."""
    fall_risk_weight: float = 0.0
    """w in [0, 1]: each push is scored VIG_push x (1 - w x risk), risk in [0, 1] a
    heuristic of how likely the push makes an object fall or tip, from the belief alone
    (`fall_risk`); the best score is compared with the view (`rule`). 0: off (the paper's)."""
    tip_aspect: tuple[float, float] = (1.0, 2.0)
    """The tipping risk of a pushed object rises from 0 at the first height / width (along
    the push) to 1 at the second (`fall_risk`)."""

    def validate(self) -> None:
        if self.delta_view <= 0:
            raise ValueError(f"delta_view={self.delta_view}: must be > 0")
        if self.push_candidates < 1:
            raise ValueError(f"push_candidates={self.push_candidates}: must be >= 1")
        if self.gains not in GAIN_VIEWS:
            raise ValueError(f"gains={self.gains!r}: allowed {', '.join(GAIN_VIEWS)}")
        if self.rule not in SELECTION_RULES:
            raise ValueError(f"rule={self.rule!r}: allowed {', '.join(SELECTION_RULES)}")
        start, end = self.push_window
        if not 0.0 <= start < end <= 1.0:
            raise ValueError(f"push_window={self.push_window}: need 0 <= start < end <= 1")
        if not 0.0 <= self.fall_risk_weight <= 1.0:
            raise ValueError(f"fall_risk_weight={self.fall_risk_weight}: allowed [0, 1]")
        if not 0.0 <= self.tip_aspect[0] < self.tip_aspect[1]:
            raise ValueError(f"tip_aspect={self.tip_aspect}: need 0 <= low < high")

    def in_push_window(self, step: int, budget: int) -> bool:
        """Whether step `step` (0-based) of a `budget`-action episode lies in `push_window`."""
        start, end = self.push_window
        return start * budget <= step < end * budget


@dataclass
class PushOption:
    """A push candidate with its predicted outcome."""

    push: Push
    belief: Belief
    """Predicted post-push belief (`PushPredictor`: the manipulation CNABU's, gated or not):
    the map if this push is executed."""
    vig_push: float
    best_view: int
    """Fixed-set index of the best view on the predicted belief (-1: the policy's view)."""
    p_changed: torch.Tensor
    """[1, X, Y] the push CNABU's probability that the push changes each column."""
    fall_risk: float | None = None
    """The estimated risk that the push makes an object fall or tip (`fall_risk`; None:
    not estimated, `fall_risk_weight` 0)."""
    score: float | None = None
    """What the selector ranks and compares: VIG_push x (1 - fall_risk_weight x fall_risk)
    (None: VIG_push)."""

    def __post_init__(self) -> None:
        if self.score is None:
            self.score = self.vig_push


class ActionSelector:
    """Scores push candidates and decides between the proposed view and the best push."""

    def __init__(
        self,
        shelf: ShelfGeometry,
        grid: GridSpec,
        predictor: PushPredictor | None,
        push_config: PushConfig,
        config: SelectorConfig | None = None,
        view_policy: Callable[[Belief], tuple[torch.Tensor, torch.Tensor]] | None = None,
        device: str | torch.device = "cpu",
        weight: VoxelWeight = "entropy",
    ):
        """`weight`: the VIG's per-voxel weight (`vig.gain_inputs`), the same for both gains."""
        self.cfg = config or SelectorConfig()
        self.cfg.validate()
        policy_gains = self.cfg.gains == "policy" and self.cfg.rule == "paper"
        self.view_policy = view_policy if policy_gains else None
        self.weight = weight
        self.shelf, self.grid = shelf, grid
        self.predictor = predictor
        self.push_config = push_config
        self.poses = look_at_pose(*fixed_views(shelf)).to(device)
        self._fixed_gains: ViewGains | None = None
        if self.cfg.batched and predictor is not None and self.view_policy is None:
            self._gains()  # pushing POMDP methods: cast before any step, outside its timing

    def view_gain(self, belief: Belief, position: torch.Tensor, target: torch.Tensor) -> float:
        """VIG of one view (the proposed one) on the current belief."""
        pose = look_at_pose(position.reshape(1, 3).float(), target.reshape(1, 3).float())
        p, h = gain_inputs(belief.element(0), self.weight)
        return float(vig(p, pose, self.grid, self.cfg.vig, weight=h)[0, 0])

    def fixed_view_gains(self, belief: Belief) -> torch.Tensor:
        """[B, V] VIG of the fixed views on each map of `belief` (batched: one pass over
        maps x views x rays; reference: one dense visibility pass per map)."""
        return self._gains_for(*gain_inputs(belief, self.weight))

    def _gains_for(self, p: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """[B, V] VIG of the fixed views for occupancy p and voxel weights h [B, X, Y, Z]."""
        if self.cfg.batched:
            return self._gains()(p, weight=h)
        return torch.stack(
            [dense_vig(m, self.poses, self.grid, self.cfg.vig, w) for m, w in zip(p, h)]
        )

    def _gains(self) -> ViewGains:
        """The fixed set's rays, cast once."""
        if self._fixed_gains is None:
            self._fixed_gains = ViewGains(self.poses, self.grid, self.cfg.vig)
        return self._fixed_gains

    def best_view_gain(self, belief: Belief, proposed: float | None = None) -> float:
        """VIG_nbv for the decision: the best fixed-set view's VIG on the current belief. With
        a view policy it is the VIG of the policy's view: `proposed`, the gain of the view this
        step would execute, when there is one (a fresh query could draw another view), else
        the policy is asked."""
        if self.view_policy is not None:
            if proposed is not None:
                return proposed
            return self.view_gain(belief, *self.view_policy(belief))
        return float(self.fixed_view_gains(belief.element(0)).max())

    def two_view_gain(self, belief: Belief) -> float:
        """View-then-view of `rule="two-step"` on the current belief: VIG(v1) + VIG(v2 | v1
        seen), v1 the best fixed-set view and v2 the best other one with v1's expected
        visibility counted as seen (the two-step value of the POMDP ranking,
        `proposers.two_step_values`, for its row v1), under the selector's ray casting."""
        p, h = gain_inputs(belief.element(0), self.weight)
        first = self._gains_for(p, h)[0]
        v1 = int(first.argmax())
        seen = visibility(p[0], self.poses[v1 : v1 + 1], self.grid, self.cfg.vig)
        second = self._gains_for(p, h * (1 - seen))[0]
        second[v1] = float("-inf")
        return float(first[v1] + second.max().clamp(min=0))

    def swept_volumes(self, pushes: list[Push]) -> list[SweptVolume]:
        """What the gripper sweeps in each push (its first entry heading, roll 0)."""
        return [push.predicted_swept(self.push_config, self.shelf) for push in pushes]

    def predict(self, belief: Belief, swept: Sequence[SweptVolume]) -> tuple[Belief, torch.Tensor]:
        """Predicted post-push beliefs [P] of the candidates (`swept_volumes`) and P(changed)
        [P, X, Y] (manipulation CNABU): one forward pass (batched), or one per candidate
        (reference)."""
        if self.cfg.batched:
            return self.predictor.predict_pushes(belief.element(0), swept)
        each = [self.predictor.predict(belief.element(0), s) for s in swept]
        return Belief.cat([b for b, _ in each]), torch.cat([p for _, p in each])

    def evaluate_pushes(self, belief: Belief, pushes: list[Push]) -> list[PushOption]:
        """Predicted belief, VIG_push, fall risk (when weighted) and score of each candidate."""
        if not pushes:
            return []
        if self.predictor is None:
            raise RuntimeError("push candidates need the manipulation CNABU (no predictor loaded)")
        swept = self.swept_volumes(pushes)
        predicted, p_changed = self.predict(belief, swept)
        beliefs = [predicted.element(i) for i in range(len(pushes))]
        changed = [p_changed[i : i + 1] for i in range(len(pushes))]
        if self.view_policy is not None:
            gains = [self.view_gain(b, *self.view_policy(b)) for b in beliefs]
            best = [-1] * len(pushes)
        else:
            by_view = self.fixed_view_gains(predicted).cpu()
            best = by_view.argmax(dim=1).tolist()
            gains = [float(by_view[i, v]) for i, v in enumerate(best)]
        w = self.cfg.fall_risk_weight
        if w == 0:
            return [PushOption(*o) for o in zip(pushes, beliefs, gains, best, changed)]
        longest = self.push_config.max_length
        risk = fall_risk(belief.element(0), swept, self.grid, longest, self.cfg.tip_aspect)
        risks = risk.risk.tolist()
        return [
            PushOption(*o, fall_risk=r, score=o[2] * (1 - w * r))
            for o, r in zip(zip(pushes, beliefs, gains, best, changed), risks)
        ]

    def best(self, options: list[PushOption]) -> PushOption:
        """The best-scored push candidate."""
        return max(options, key=lambda o: o.score)

    def choose(
        self, vig_nbv: float, options: list[PushOption], two_views: float | None = None
    ) -> PushOption | None:
        """The push to execute, or None for the view: the best-scored push unless what it
        must reach (`rule`) exceeds its score: Delta_view x VIG_nbv ("paper"), or the
        view-then-view gain `two_views` (`two_view_gain`, "two-step")."""
        ranked = self.above_bar(vig_nbv, options, two_views)
        return ranked[0] if ranked else None

    def above_bar(
        self, vig_nbv: float, options: list[PushOption], two_views: float | None = None
    ) -> list[PushOption]:
        """The push candidates whose score reaches what `rule` asks (see `choose`), best
        first."""
        if not options:
            return []
        if self.cfg.rule == "two-step":
            if two_views is None:
                raise ValueError("rule='two-step': choose needs the view-then-view gain")
            bar = two_views
        else:
            bar = vig_nbv * self.cfg.delta_view
        ranked = sorted(options, key=lambda o: o.score, reverse=True)
        return [o for o in ranked if o.score >= bar]


@dataclass
class FallRisk:
    """`fall_risk`'s terms per candidate p and object instance i (connected region of one
    label, `mapping.topdown.object_instances`), kept so that they can be inspected."""

    carry: torch.Tensor
    """[P, I] how far (m) the rigid prediction carries each instance (<= 0: not pushed)."""
    tip: torch.Tensor
    """[P, I] tipping risk from the instance's height over its width along the push."""
    blocked: torch.Tensor
    """[P, I] fraction of the instance's cells the rigid motion puts on another instance, a
    wall or past the front edge (off the board)."""
    risk: torch.Tensor
    """[P] max over the instances of carry / max_length x (1 - (1 - tip) (1 - blocked)), in
    [0, 1]; 0: nothing pushed."""


@dataclass
class _Objects:
    """The belief's object instances as cells of the top-down map."""

    map: torch.Tensor
    """[X, Y] long: instance id + 1 per cell (0: none)."""
    cells: torch.Tensor
    """[N, 2] long: (x, y) indices of the instances' cells."""
    centres: torch.Tensor
    """[N, 2] world (x, y) of those cells."""
    ids: torch.Tensor
    """[N] long: the instance of each cell, 0 .. I - 1."""
    height: torch.Tensor
    """[I] top of each instance's occupied voxels above the grid's floor (m)."""

    @property
    def count(self) -> int:
        return len(self.height)


def _objects(belief: Belief, grid: GridSpec, cfg: RigidPushConfig) -> _Objects:
    """The instances of batch element 0, as the rigid push prediction finds them."""
    maps = top_down_maps(belief)
    inst = torch.from_numpy(object_instances(maps, cfg.occupied_threshold, cfg.min_instance_cells))
    cells = torch.nonzero(inst)
    ids = inst[cells[:, 0], cells[:, 1]] - 1
    occupied = belief.occupancy_prob()[0].cpu() > cfg.occupied_threshold
    levels = torch.arange(1, grid.shape[2] + 1)
    top = (occupied * levels).amax(-1)[cells[:, 0], cells[:, 1]].float() * grid.voxel_size
    count = int(inst.max())
    height = torch.zeros(count).scatter_reduce(0, ids, top, reduce="amax", include_self=False)
    origin = torch.tensor(grid.origin[:2], dtype=torch.float32)
    centres = origin + (cells.float() + 0.5) * grid.voxel_size
    return _Objects(inst, cells, centres, ids, height)


def _per_instance(values: torch.Tensor, ids: torch.Tensor, count: int, reduce: str):
    """[P, I] reduction ("amin", "amax", "sum") of per-cell values [P, N] over each instance."""
    fill = {"amin": float("inf"), "amax": float("-inf"), "sum": 0.0}[reduce]
    out = torch.full((values.shape[0], count), fill, dtype=values.dtype)
    index = ids.expand_as(values)
    if reduce == "sum":
        return out.scatter_add(1, index, values)
    return out.scatter_reduce(1, index, values, reduce=reduce, include_self=True)


def fall_risk(
    belief: Belief,
    swept: Sequence[SweptVolume],
    grid: GridSpec,
    max_length: float,
    tip_aspect: tuple[float, float] = (1.0, 2.0),
    cfg: RigidPushConfig | None = None,
) -> FallRisk:
    """The risk that each push makes an object fall or tip, from the belief (batch 1) and
    what the gripper sweeps; no simulator, no ground truth. All candidates at once.

    The pushed instances and how far they go are those of the rigid push prediction
    (`mapping.push_prior.rigid_push`: an instance in the band the gripper's footprint covers
    ahead of its leading edge is carried to the stroke's end). An instance's risk is how far
    it is carried, as a fraction of the longest stroke (`max_length`, m), times a hazard:
    1 - (1 - tip) (1 - blocked), where tip rises from 0 to 1 as its height over its width
    along the push goes from `tip_aspect[0]` to `tip_aspect[1]` (tall, narrow objects tip),
    and blocked is the share of its cells the rigid motion carries onto another instance,
    into a wall or past the front edge of the board (y index 0). A push's risk is its
    pushed instances' largest. With `tip_aspect` near (0, 0) every pushed object counts as
    tipping and the risk is the carry alone.
    """
    cfg = cfg or RigidPushConfig()
    objects = _objects(belief, grid, cfg)
    if objects.count == 0:
        empty = torch.zeros(len(swept), 0)
        return FallRisk(empty, empty, empty, torch.zeros(len(swept)))
    d = torch.tensor(np.stack([s.direction for s in swept]), dtype=torch.float32)
    carry = _carried(objects, swept, d, grid.voxel_size)
    tip = _tipping(objects, d, grid.voxel_size, tip_aspect)
    blocked = _blocked(objects, d, carry, grid)
    hazard = 1 - (1 - tip) * (1 - blocked)
    risk = (carry.clamp(min=0) / max_length).clamp(max=1) * hazard
    return FallRisk(carry, tip, blocked, risk.amax(1))


def _carried(
    objects: _Objects, swept: Sequence[SweptVolume], d: torch.Tensor, voxel: float
) -> torch.Tensor:
    """[P, I] how far (m) each push carries each instance under `rigid_push`'s rule: the
    stroke's length less the distance from the footprint's leading edge to the instance's
    nearest cell in the band (-inf: no cell in the band)."""
    start = torch.tensor([s.start for s in swept], dtype=torch.float32)
    length = torch.tensor([s.length for s in swept], dtype=torch.float32)[:, None]
    lead, lo, hi = (
        torch.tensor(v, dtype=torch.float32)[:, None] for v in zip(*(s.profile() for s in swept))
    )
    rel = objects.centres[None] - start[:, None]  # [P, N, 2]
    along = (rel * d[:, None]).sum(-1) - lead
    lateral = rel[..., 1] * d[:, None, 0] - rel[..., 0] * d[:, None, 1]
    ahead = (lateral >= lo) & (lateral <= hi) & (along >= -voxel)
    nearest = torch.where(ahead, along, float("inf"))
    return torch.minimum(
        length, length - _per_instance(nearest, objects.ids, objects.count, "amin")
    )


def _tipping(
    objects: _Objects, d: torch.Tensor, voxel: float, aspect: tuple[float, float]
) -> torch.Tensor:
    """[P, I] tipping risk: height over the extent along each push direction d [P, 2]."""
    proj = objects.centres @ d.T  # [N, P]
    n = objects.count
    extent = (
        _per_instance(proj.T, objects.ids, n, "amax")
        - _per_instance(proj.T, objects.ids, n, "amin")
        + voxel
    )
    ratio = objects.height[None] / extent
    return ((ratio - aspect[0]) / (aspect[1] - aspect[0])).clamp(0, 1)


def _blocked(
    objects: _Objects, d: torch.Tensor, carry: torch.Tensor, grid: GridSpec
) -> torch.Tensor:
    """[P, I] share of each carried instance's cells that land on another instance, in a wall
    or off the front edge when moved by `carry` [P, I] (m) along d [P, 2]."""
    moved = carry.clamp(min=0)[:, objects.ids]  # [P, N]
    shift = torch.round(moved[..., None] * d[:, None] / grid.voxel_size).long()
    to = objects.cells[None] + shift  # [P, N, 2]
    nx, ny = grid.shape[:2]
    inside = (to[..., 0] >= 0) & (to[..., 0] < nx) & (to[..., 1] >= 0) & (to[..., 1] < ny)
    there = objects.map[to[..., 0].clamp(0, nx - 1), to[..., 1].clamp(0, ny - 1)]
    other = (there > 0) & (there != objects.ids[None] + 1)
    bad = (~inside | other).float()
    cells = torch.bincount(objects.ids, minlength=objects.count).float()
    return _per_instance(bad, objects.ids, objects.count, "sum") / cells
