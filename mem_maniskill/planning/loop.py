"""The mapping loop: `run_episode(seed, method, budget)` on MEM-Shelf-v1 with the CNABU belief.

Each step proposes a view (the method's view proposer; the first reachable candidate), and
for pushing methods samples feasible pushes, predicts their outcome with the manipulation
CNABU and lets the action selector choose (except on the budget's last action, which is a
view: a push's gain is collected by the views after it, and outside the selector's
`push_window`). A view is executed, rendered, fused and applied with the observation CNABU
(`view_update`); a push is executed physically and its post-push belief becomes the map
(`EpisodeConfig.post_push_belief`: the push CNABU's prediction, that prediction gated, or
in privileged analysis runs the sim's true object motions). Ground truth is recomputed
after every push. The episode ends at the budget, when the map is 99 % certain, when
nothing is feasible, or (ToF methods) at the first fall.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
import torch

from mem_maniskill.cnabu.inference import (
    WEIGHTS_DIR,
    ClassicalUpdater,
    CNABUUpdater,
    PushPredictor,
    UnshownClasses,
    check_unshown_classes,
    load_observation_updater,
    load_push_predictor,
)
from mem_maniskill.envs.catalogue import NUM_CLASSES
from mem_maniskill.envs.privileged import oracle_post_push_belief, scene_parts
from mem_maniskill.envs.rollout import (
    PushRollout,
    map_boxes,
    rollout_falls,
    rollout_post_push_belief,
)
from mem_maniskill.mapping.belief import PRIOR_VARIANCE, Belief
from mem_maniskill.mapping.fusion import Evidence, FusionConfig
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.post_push import (
    POST_PUSH_BELIEFS,
    PostPushBelief,
    PostPushGate,
    PostPushTrack,
    tracked_belief,
)
from mem_maniskill.planning.approach import ApproachConfig, approach_clear
from mem_maniskill.planning.informed import InformedPushConfig, InformedPushSampler
from mem_maniskill.planning.proposers import (
    POMDPViews,
    RandomViews,
    RepeatAvoidance,
    ViewCandidate,
)
from mem_maniskill.planning.pushes import Push, PushSampler, RandomPushConfig, RandomPushSampler
from mem_maniskill.planning.records import METRIC_KEYS, PushEvents, StepRecord
from mem_maniskill.planning.selector import ActionSelector, PushOption, SelectorConfig
from mem_maniskill.planning.vig import VOXEL_WEIGHTS, VIGConfig, VoxelWeight

DEFAULT_POLICY = WEIGHTS_DIR / "nbv_sac.zip"
DEFAULT_PRIVILEGED_POLICY = WEIGHTS_DIR / "nbv_sac_privileged.zip"


@dataclass(frozen=True)
class Method:
    """A mapping method: how views are proposed and pushes sampled."""

    name: str
    views: Literal["random", "pomdp", "rl"]
    pushes: Literal["none", "random", "informed"] = "none"
    variant: Literal["us|uo", "uo|uo"] = "us|uo"
    """Informed sampling: uncertainty of the distance map | of the pushing corridor."""
    stop_on_fall: bool = False
    """Terminate at the first push that makes an object fall or tip (ToF)."""
    policy: Literal["uncertainty", "privileged"] = "uncertainty"
    """RL views: the policy trained with the uncertainty reward or the privileged one."""
    post_push_oracle: bool = False
    """Privileged analysis, not a mapping method: after an executed push the map is the
    pre-push belief moved by the sim's true object motions (`post_push_belief="oracle"`),
    whatever the episode config says. It bounds what a perfect push model would give."""

    @property
    def seeded(self) -> bool:
        """Whether its episodes make random choices (`episode_seed`: random views, sampled
        pushes, a view policy's samples). The POMDP view ranking makes none: its trials of a
        scene are one and the same episode, so a suite runs one."""
        return not (self.views == "pomdp" and self.pushes == "none")


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("random-view", "random"),
        Method("pomdp-cnabu-view", "pomdp"),
        Method("pomdp-cnabu-push", "pomdp", "random"),
        Method("pomdp-cnabu-push-tof", "pomdp", "random", stop_on_fall=True),
        Method("pomdp-cnabu-informed", "pomdp", "informed", "us|uo"),
        Method("pomdp-cnabu-informed-uo", "pomdp", "informed", "uo|uo"),
        Method("pomdp-cnabu-push-oracle", "pomdp", "random", post_push_oracle=True),
        Method("pomdp-cnabu-informed-oracle", "pomdp", "informed", post_push_oracle=True),
        Method("rl-cnabu-view", "rl"),
        Method("rl-cnabu-view-privileged", "rl", policy="privileged"),
        Method("rl-cnabu-push", "rl", "informed", "us|uo"),
    )
}


def get_method(name: str | Method) -> Method:
    """A registered method by name (or the Method itself)."""
    if isinstance(name, Method):
        return name
    if name not in METHODS:
        raise ValueError(f"method={name!r}: allowed {', '.join(METHODS)}")
    return METHODS[name]


def episode_seed(seed: int, trial: int) -> int:
    """The seed of everything stochastic in the episode of scene `seed`, trial `trial` (random
    views and pushes): the scene seed itself for trial 0, so one-trial runs keep their
    episodes, and an independent stream for every further trial."""
    if trial < 0:
        raise ValueError(f"trial={trial}: must be >= 0")
    if trial == 0:
        return seed
    return int(np.random.SeedSequence([seed, trial]).generate_state(1)[0])


def _view_vig() -> VIGConfig:
    return VIGConfig(stride=8)


@dataclass
class EpisodeConfig:
    """Everything of an episode except the scene seed, the method, the trial and the budget."""

    camera_width: int = 320
    camera_height: int = 240
    obs_weights: Path | None = None
    """Observation CNABU (default: the shipped assets/weights/cnabu_obs.pt)."""
    push_weights: Path | None = None
    """Manipulation CNABU (default: the shipped assets/weights/cnabu_push.pt)."""
    unshown_classes: UnshownClasses = "prior"
    """"prior": both CNABUs give no evidence to a class no frame of the episode has shown
    (`cnabu.inference`); "learned": their evidence as predicted, hallucinated classes too."""
    post_push_occupancy: Literal["model", "tempered"] = "model"
    """The post-push belief's occupancy: the push CNABU's as predicted, or "tempered": its
    evidence scaled by 1 - P(changed) per column (`PushPredictor.temper_occupancy`), so that
    the views after a push can overwrite what the push may have moved."""
    post_push_belief: PostPushBelief = "rollout"
    """The map after an executed push: "rollout" (the default, chosen with `rollout_veto` on
    the validation episodes of `tasks/benchmark/val_push.yaml`), the executed push simulated
    on the map's own objects (`envs.rollout`: what an ensemble of rollouts agrees on is
    carried, what it disputes goes back to the prior, the rest stays; no scene state is
    read); "gated", the pre-push belief wherever the push can change nothing, the prediction
    weighted by P(changed) and softened where it can (`post_push_gate`); "model", the push
    CNABU's prediction as it is; "oracle" (privileged analysis, never a default), the
    pre-push belief with each object's cells moved by its true motion read from the sim.
    Push candidates are scored on the gated prediction under every setting but "model"."""
    post_push_gate: PostPushGate = field(default_factory=PostPushGate)
    """The gated post-push belief (`mapping.post_push.gated_belief`)."""
    post_push_rollout: PushRollout = field(default_factory=PushRollout)
    """The rollout of a push on the map's objects (`post_push_belief="rollout"`,
    `rollout_veto`)."""
    rollout_veto: bool = True
    """Before a chosen push is executed, roll it out on the map's objects
    (`envs.rollout.rollout_falls`); if an object falls, tips or comes to the front edge there,
    the push is not made (`push_vetoed` in the step's record counts the pushes vetoed).
    False: every chosen push is executed (the paper's)."""
    veto_next: bool = False
    """With `rollout_veto`: a vetoed push passes the turn to the next-best candidate that
    still reaches the selector's bar (and is checked the same way); False: to the view."""
    post_push_look: bool = True
    """After an executed push, fuse the wrist camera's frame where the arm leaves the shelf
    (in front of it at the tool's height, looking in along the push's entry axis), as part
    of the push action: the robot sees the pushed region on its way out. The candidates are
    scored without it. (With `post_push_forget` 0.3, the default pair, chosen on the
    validation scenes of `tasks/benchmark/val_informed.yaml`.)"""
    post_push_forget: float | None = 0.3
    """After an executed push, the map's columns whose P(changed) (push CNABU) exceeds this
    return to the uniform prior, so that the look on the way out and the next views write
    them fresh instead of arguing with the pre-push evidence; push candidates are still
    scored on the predicted belief. None: the predicted belief becomes the map as it is.
    Not applied to the rollout's or the oracle's map."""
    post_push_track: PostPushTrack = field(default_factory=PostPushTrack)
    """With `enabled`: the frame on the way out (`post_push_look`) also places the objects
    the push may have moved: each is moved by the rigid motion that best explains that frame,
    or kept where it stood (`mapping.post_push.tracked_belief`), before the frame is fused.
    Not applied to the oracle's map."""
    policy: Path | None = None
    """NBV policy of the RL methods (SAC, uncertainty reward; default: the shipped
    assets/weights/nbv_sac.zip)."""
    privileged_policy: Path | None = None
    """NBV policy of RL-CNABU-View-Privileged (SAC, privileged reward; default: the shipped
    assets/weights/nbv_sac_privileged.zip)."""
    repeats: RepeatAvoidance = field(default_factory=RepeatAvoidance)
    """Avoiding near-repeat views: RL methods draw from the policy instead of repeating
    (`policy_samples`, on), the POMDP ranking can put non-repeats first (`fixed_set`, off)."""
    view_vig: VIGConfig = field(default_factory=_view_vig)
    """Ray casting of the POMDP view ranking."""
    lookahead: bool = True
    """Two-step look-ahead of the POMDP view ranking."""
    vig_weight: VoxelWeight = "entropy"
    """Per-voxel weight of every VIG of the episode (POMDP view ranking, VIG_nbv, VIG_push):
    "entropy" of the expected occupancy (the paper's), or "information", what one more
    observation tells about the voxel's Beta belief (falls with evidence; `vig.gain_inputs`)."""
    selector: SelectorConfig = field(default_factory=SelectorConfig)
    approach: ApproachConfig = field(default_factory=ApproachConfig)
    """Push candidates whose ways in and out cross the map's objects are not proposed
    (`planning.approach`)."""
    random_push: RandomPushConfig = field(default_factory=RandomPushConfig)
    informed: InformedPushConfig = field(default_factory=InformedPushConfig)
    completion: float = 0.99
    """Stop when this fraction of the map's voxels is certain (`map_certainty`)."""
    certain_threshold: float = 0.1
    """A voxel is certain when its occupancy uncertainty u_o is below this fraction of the
    prior's (the push samplers' targets have their own threshold, `informed`)."""
    view_tries: int = 40
    """View candidates tried per step before giving up on a view."""
    device: str = "cpu"

    def policy_path(self, privileged: bool) -> Path:
        """The NBV policy file an RL method loads: the given one or the shipped default."""
        if privileged:
            return self.privileged_policy or DEFAULT_PRIVILEGED_POLICY
        return self.policy or DEFAULT_POLICY

    def validate(self) -> None:
        if not 0 < self.completion <= 1:
            raise ValueError(f"completion={self.completion}: allowed (0, 1]")
        if not 0 < self.certain_threshold <= 1:
            raise ValueError(f"certain_threshold={self.certain_threshold}: allowed (0, 1]")
        if self.view_tries < 1:
            raise ValueError(f"view_tries={self.view_tries}: must be >= 1")
        if self.vig_weight not in VOXEL_WEIGHTS:
            raise ValueError(f"vig_weight={self.vig_weight!r}: allowed {', '.join(VOXEL_WEIGHTS)}")
        if self.post_push_belief not in POST_PUSH_BELIEFS:
            raise ValueError(
                f"post_push_belief={self.post_push_belief!r}: allowed "
                f"{', '.join(POST_PUSH_BELIEFS)}"
            )
        check_unshown_classes(self.unshown_classes)
        self.post_push_gate.validate()
        self.post_push_rollout.validate()
        self.post_push_track.validate()
        if self.post_push_track.enabled and not self.post_push_look:
            raise ValueError(
                "post_push_track.enabled=True: needs post_push_look=True (the frame it tracks in)"
            )
        if self.post_push_forget is not None and not 0.0 < self.post_push_forget < 1.0:
            raise ValueError(f"post_push_forget={self.post_push_forget}: allowed (0, 1) or None")
        if not (8 <= self.camera_width <= 4096 and 8 <= self.camera_height <= 4096):
            raise ValueError(
                f"camera_width/camera_height={self.camera_width}x{self.camera_height}: "
                "allowed 8..4096"
            )
        self.view_vig.validate("view_vig.")
        self.repeats.validate("repeats.")
        self.selector.validate()
        self.approach.validate()
        self.random_push.validate()
        self.informed.validate()


@dataclass
class EpisodeLog:
    """Per-step records (a steps.jsonl line each) and the episode summary."""

    seed: int
    method: str
    trial: int = 0
    steps: list[StepRecord] = field(default_factory=list)
    summary: dict = field(default_factory=dict)


@dataclass
class StepContext:
    """What a step did, for recorders (video frames, plots)."""

    step: StepRecord
    belief: Belief
    grid: GridSpec
    candidates: list[Push]
    chosen: Push | None
    stages: object | None
    """The informed sampler's `InformedStages` of this step (None otherwise)."""
    evidence: Evidence | None = None
    """The frame this step fused: its view's, or a push's look on the way out (None: the
    move was infeasible, or a push without the look)."""


class Scorer(Protocol):
    """Map quality against the true scene, supplied by the caller (eval): the loop itself never
    sees the ground truth."""

    def scene_changed(self, grid: GridSpec) -> None:
        """The scene was reset or pushed: the truth on `grid` is to be rebuilt."""

    def __call__(self, belief: Belief) -> dict[str, float]:
        """`map_metrics` of the belief (`records.METRIC_KEYS`)."""


def map_certainty(belief: Belief, threshold: float, index: int = 0) -> float:
    """Fraction of voxels whose occupancy uncertainty is below `threshold` of the prior's."""
    u = belief.occupancy_uncertainty()[index] / PRIOR_VARIANCE
    return float((u < threshold).float().mean())


@dataclass
class ViewOutcome:
    """What one view step did: the planned move (`ArmMove`), its evidence (None when the
    move was infeasible and nothing was observed) and the belief after it."""

    move: Any
    evidence: Evidence | None
    belief: Belief


def view_update(
    u,
    updater: ClassicalUpdater | CNABUUpdater,
    belief: Belief,
    position: torch.Tensor,
    target: torch.Tensor,
    fusion: FusionConfig,
    device: str = "cpu",
    on_waypoint=None,
    step_env=None,
) -> ViewOutcome:
    """One view step on env `u` (unwrapped `MEMShelfEnv`): move the camera to look from
    `position` [3] at `target` [3] and, if the move was feasible, fuse the frame and update
    `belief` (every control step through `step_env`, e.g. a RecordEpisode wrapper)."""
    move = u.move_camera(position[None], target[None], on_waypoint=on_waypoint, step_env=step_env)
    if not move[0].feasible:
        return ViewOutcome(move[0], None, belief)
    evidence = u.observe(updater.grid, fusion, device)
    return ViewOutcome(move[0], evidence, updater.update(belief, evidence))


def _round(v: torch.Tensor | list | tuple, n: int = 4) -> list[float]:
    return [round(float(x), n) for x in v]


class Episode:
    """State of one episode: models, proposer, sampler, selector, belief; executes actions."""

    def __init__(self, env, method: Method, cfg: EpisodeConfig, seed: int):
        """`seed`: the `episode_seed` of the random choices (the scene is already reset)."""
        self.env = env  # skills step through its wrappers (TimeLimit, RecordEpisode)
        self.u = env.unwrapped
        self.method, self.cfg, self.seed = method, cfg, seed
        self.post_push = "oracle" if method.post_push_oracle else cfg.post_push_belief
        self.updater = load_observation_updater(cfg.obs_weights, cfg.device, cfg.unshown_classes)
        self.grid = self.updater.grid
        shelf = self.u.task_config.shelf
        self.fusion = FusionConfig(
            near=self.u.task_config.camera.near, far=self.u.task_config.camera.far
        )
        view_policy = None
        if method.views == "random":
            self.views = RandomViews(shelf, seed)
        elif method.views == "pomdp":
            self.views = POMDPViews(
                shelf, self.grid, cfg.view_vig, cfg.lookahead, cfg.vig_weight, cfg.repeats
            )
        else:
            from mem_maniskill.planning.rl_views import RLViews  # SB3 only where needed

            path = cfg.policy_path(method.policy == "privileged")
            self.views = RLViews(shelf, self.grid, path, repeats=cfg.repeats, seed=seed)
            view_policy = self.views.view_for
        predictor: PushPredictor | None = None
        self.sampler: PushSampler | None = None
        if method.pushes != "none":
            gate = None if self.post_push == "model" else cfg.post_push_gate
            tempered = cfg.post_push_occupancy == "tempered"
            predictor = load_push_predictor(
                cfg.push_weights, cfg.device, tempered, gate, cfg.unshown_classes
            )
            if predictor.grid.shape != self.grid.shape:
                raise ValueError(
                    f"push model grid {predictor.grid.shape} != observation model grid "
                    f"{self.grid.shape}"
                )
            if method.pushes == "random":
                push = self.u.push_config
                self.sampler = RandomPushSampler(self.grid, cfg.random_push, seed, push)
            else:
                informed = replace(cfg.informed, variant=method.variant)
                self.sampler = InformedPushSampler(self.grid, informed, self.u.push_config)
        self.selector = ActionSelector(
            shelf,
            self.grid,
            predictor,
            self.u.push_config,
            cfg.selector,
            view_policy,
            cfg.device,
            cfg.vig_weight,
        )
        self.belief = Belief.prior(self.grid, NUM_CLASSES, device=cfg.device)
        self.visited: set[int] = set()
        self.displacement = 0.0
        self.evidence: Evidence | None = None
        """The frame the last action fused (None: it fused none)."""
        self.certainty = map_certainty(self.belief, cfg.certain_threshold)

    def pick_view(self) -> tuple[ViewCandidate | None, int, ViewCandidate | None]:
        """The first reachable view candidate (None after `view_tries`), how many were tried,
        and the first one tried (the proposer's own view)."""
        tries, first = 0, None
        for cand in self.views.candidates(self.belief, self.visited):
            tries += 1
            first = first or cand
            if self.u.plan_camera_move(cand.position, cand.target).feasible:
                return cand, tries, first
            if tries >= self.cfg.view_tries:
                break
        return None, tries, first

    def sample_pushes(self) -> list[Push]:
        def physical(pushes: list[Push]) -> list[bool]:
            args = ([p.start for p in pushes], [p.direction for p in pushes])
            if self.cfg.selector.batched:  # IK and collision checks of all as one batch
                return self.u.pushes_feasible(*args, [p.length for p in pushes])
            return [self.u.push_feasible(p.start, p.direction, p.length) for p in pushes]

        def feasible(pushes: list[Push]) -> list[bool]:
            shelf, push = self.u.task_config.shelf, self.u.push_config
            clear = approach_clear(self.belief, self.grid, pushes, push, shelf, self.cfg.approach)
            keep = [p for p, c in zip(pushes, clear) if c]
            ok = iter(physical(keep) if keep else [])
            return [c and next(ok) for c in clear]

        return self.sampler.sample(self.belief, self.cfg.selector.push_candidates, feasible)

    def decide(self, may_push: bool) -> _Decision:
        """Phase 1: the next view and its gain, then (when `may_push`) the push candidates, their
        predicted gains and the selector's choice."""
        t0 = time.perf_counter()
        view, tries, first = self.pick_view()
        d = _Decision(t0, view, tries, time.perf_counter() - t0)
        if view is None and self.views.counts_unreachable:
            d.unreached = first
        if view is not None:
            d.vig_nbv = self.selector.view_gain(self.belief, view.position, view.target)
        if self.sampler is not None and may_push:
            t1 = time.perf_counter()
            d.pushes = self.sample_pushes()
            d.options = self.selector.evaluate_pushes(self.belief, d.pushes)
            if d.options:
                proposed = d.vig_nbv if view is not None else None
                d.vig_best = self.selector.best_view_gain(self.belief, proposed)
                if self.cfg.selector.rule == "two-step":
                    d.vig_two_views = self.selector.two_view_gain(self.belief)
                ranked = self.selector.above_bar(d.vig_best, d.options, d.vig_two_views)
                d.chosen = ranked[0] if ranked else None
                if ranked and view is not None and self.cfg.rollout_veto:
                    d.chosen, d.vetoed = self.first_safe(ranked)
            if view is None and d.options:
                d.chosen = self.selector.best(d.options)
            d.t_push = time.perf_counter() - t1
        return d

    def first_safe(self, ranked: list[PushOption]) -> tuple[PushOption | None, int]:
        """The first of the pushes above the bar (best first) whose rollout passes, and how
        many were vetoed before it; with `veto_next` off only the best one is tried."""
        tried = ranked if self.cfg.veto_next else ranked[:1]
        for k, option in enumerate(tried):
            if not self.rollout_fails(option.push):
                return option, k
        return None, len(tried)

    def rollout_fails(self, push: Push) -> bool:
        """Whether the push, rolled out on the map's objects (`envs.rollout.rollout_falls`),
        makes one of them fall, tip or come to the front edge."""
        task, push_cfg, cfg = self.u.task_config, self.u.push_config, self.cfg.post_push_rollout
        boxes = map_boxes(self.belief, self.grid, cfg)
        swept = push.predicted_swept(push_cfg, task.shelf)
        return bool(rollout_falls(boxes, swept, task, push_cfg, cfg).any())

    def execute_view(self, view: ViewCandidate, on_waypoint) -> None:
        """Phase 2 of a view: move, render, fuse and update the belief."""
        done = view_update(
            self.u,
            self.updater,
            self.belief,
            view.position,
            view.target,
            self.fusion,
            self.cfg.device,
            on_waypoint,
            self.env,
        )
        self.belief, self.evidence = done.belief, done.evidence
        if done.evidence is not None:
            self.views.observed(view, done.evidence)
        if view.index is not None:
            self.visited.add(view.index)

    def execute_push(self, option: PushOption, on_waypoint) -> PushEvents:
        """Phase 2 of a push: execute it physically; its post-push belief becomes the map (the
        predicted one, the rollout's, or the oracle's: the map moved by the true object
        motions), and with
        `post_push_look` the frame on the way out updates it."""
        p = option.push
        parts = scene_parts(self.u) if self.post_push == "oracle" else None
        res = self.u.execute_push(
            p.start, p.direction, p.length, on_step=on_waypoint, step_env=self.env
        )[0]
        forget, before = self.cfg.post_push_forget, self.belief
        if parts is not None:
            self.belief = oracle_post_push_belief(self.u, self.belief, self.grid, parts)
        elif self.post_push == "rollout":
            task, push_cfg = self.u.task_config, self.u.push_config
            rollout = self.cfg.post_push_rollout
            self.belief = rollout_post_push_belief(
                before, self.grid, res.swept, task, push_cfg, rollout
            )
        elif forget is not None:
            self.belief = option.belief.with_columns_forgotten(option.p_changed > forget)
        else:
            self.belief = option.belief
        self.evidence = None
        if self.cfg.post_push_look:
            evidence = self.u.observe(self.grid, self.fusion, self.cfg.device)
            if self.cfg.post_push_track.enabled and parts is None:
                stroke = (p.start, p.direction, p.length)
                self.belief, _ = tracked_belief(
                    before, self.belief, evidence, stroke, self.grid, self.cfg.post_push_track
                )
            self.belief = self.updater.update(self.belief, evidence)
            self.evidence = evidence
        self.visited.clear()  # the scene changed: every view is informative again
        moved = float(res.displacement.sum())
        self.displacement += moved
        return PushEvents(res.executed, round(moved, 4), res.fell, res.tipped, res.reason)

    def record(
        self, k: int, d: _Decision, events: PushEvents | None, metrics: dict[str, float]
    ) -> StepRecord:
        """Phase 3: the step's record, with the map's certainty and metrics after it."""
        self.certainty = map_certainty(self.belief, self.cfg.certain_threshold)
        if d.chosen is None:
            view = d.view or d.unreached
            action = dict(
                kind="view",
                position=_round(view.position),
                target=_round(view.target),
                view_index=view.index,
                view_tries=d.tries,
                reached=d.view is not None,
            )
        else:
            p = d.chosen.push
            push = Push(tuple(_round(p.start)), tuple(_round(p.direction)), round(p.length, 4))
            action = dict(kind="push", push=push, events=events)
        return StepRecord(
            step=k + 1,
            vig_nbv=round(d.vig_nbv, 3),
            vig_best_view=None if d.vig_best is None else round(d.vig_best, 3),
            vig_push=[round(o.vig_push, 3) for o in d.options],
            vig_two_views=None if d.vig_two_views is None else round(d.vig_two_views, 3),
            fall_risk=_risks(d.options),
            push_vetoed=d.vetoed,
            push_candidates=len(d.pushes),
            certainty=round(self.certainty, 5),
            displacement_m=round(self.displacement, 4),
            view_selection_s=round(d.t_view, 4),
            push_selection_s=None if d.t_push is None else round(d.t_push, 4),
            iteration_s=round(time.perf_counter() - d.t0, 4),
            **action,
            **{key: round(v, 5) for key, v in metrics.items()},
        )


@dataclass
class _Decision:
    """What phase 1 of a step found: the view, the push candidates and the chosen push."""

    t0: float
    view: ViewCandidate | None
    tries: int
    t_view: float
    unreached: ViewCandidate | None = None
    """No candidate reachable and the proposer counts that as a failed attempt: its own view."""
    vig_nbv: float = 0.0
    pushes: list[Push] = field(default_factory=list)
    options: list[PushOption] = field(default_factory=list)
    chosen: PushOption | None = None
    vig_best: float | None = None
    vig_two_views: float | None = None
    vetoed: int | None = None
    t_push: float | None = None


def _risks(options: list[PushOption]) -> list[float] | None:
    """The candidates' estimated fall risks, when the selector weighs them."""
    if not options or options[0].fall_risk is None:
        return None
    return [round(o.fall_risk, 3) for o in options]


def check_episode(
    seed: int, method: str | Method, budget: int, config: EpisodeConfig | None, trial: int
) -> tuple[Method, EpisodeConfig, int]:
    """(method, config, `episode_seed`) of an episode, every input checked (ValueError naming
    the field) before anything is built."""
    m = get_method(method)
    cfg = config or EpisodeConfig()
    cfg.validate()
    if seed < 0:
        raise ValueError(f"seed={seed}: must be >= 0")
    if budget < 1:
        raise ValueError(f"budget={budget}: must be >= 1")
    return m, cfg, episode_seed(seed, trial)


def run_episode(
    env,
    seed: int,
    method: str | Method,
    budget: int = 40,
    config: EpisodeConfig | None = None,
    on_step: Callable[[StepContext], None] | None = None,
    on_waypoint: Callable[[int], None] | None = None,
    trial: int = 0,
    scorer: Scorer | None = None,
) -> EpisodeLog:
    """Map scene `seed` of the MEM-Shelf-v1 `env` with `method` for at most `budget` actions.

    `trial` seeds the episode's random choices (`episode_seed`): the same (seed, method,
    trial) gives the same episode on the CPU backend. `scorer` (eval's ground truth) adds the
    map metrics to every step; without it the steps have none.
    `on_step(ctx)` is called after every step (e.g. to write steps.jsonl and video frames);
    `on_waypoint(k)` during arm motions.
    """
    m, cfg, rng_seed = check_episode(seed, method, budget, config, trial)
    env.reset(seed=seed)
    ep = Episode(env, m, cfg, rng_seed)
    if scorer is not None:
        scorer.scene_changed(ep.grid)
    log = EpisodeLog(seed, m.name, trial)
    reason = "budget"
    for k in range(budget):
        reason = _step(ep, k, budget, log, scorer, on_step, on_waypoint)
        if reason is not None:
            break
    log.summary = summarize(log, reason or "budget")
    return log


def _step(
    ep: Episode,
    k: int,
    budget: int,
    log: EpisodeLog,
    scorer: Scorer | None,
    on_step: Callable[[StepContext], None] | None,
    on_waypoint: Callable[[int], None] | None,
) -> str | None:
    """One step: decide, act, record; the reason the episode ends here, or None."""
    # A push pays off only through the views after it (VIG_push is the gain of the best
    # view on the pushed scene), so the budget's last action is always a view.
    window = ep.cfg.selector.in_push_window(k, budget)
    d = ep.decide(ep.certainty < ep.cfg.completion and k < budget - 1 and window)
    events = None
    if d.view is None and d.chosen is None:
        if d.unreached is None:
            return "no_feasible_action"
        ep.views.unreached(d.unreached)  # a failed attempt: nothing moves, nothing is seen
    elif d.chosen is None:
        ep.execute_view(d.view, on_waypoint)
    else:
        events = ep.execute_push(d.chosen, on_waypoint)
        if scorer is not None:
            scorer.scene_changed(ep.grid)
    rec = ep.record(k, d, events, scorer(ep.belief) if scorer is not None else {})
    log.steps.append(rec)
    if on_step is not None:
        stages = getattr(ep.sampler, "stages", None) if d.pushes else None
        chosen = d.chosen.push if d.chosen else None
        on_step(StepContext(rec, ep.belief, ep.grid, d.pushes, chosen, stages, ep.evidence))
    if ep.method.stop_on_fall and events is not None and events.collision:
        return "fell"
    if ep.certainty >= ep.cfg.completion:
        return "certainty"
    return None


def summarize(log: EpisodeLog, reason: str) -> dict:
    """The episode's summary.json: final map quality, pushing cost, mean timings."""
    steps = log.steps
    last = steps[-1] if steps else None
    push_times = [s.push_selection_s for s in steps if s.push_selection_s is not None]
    pushes = [s for s in steps if s.kind == "push"]

    def final(key: str) -> float | None:
        return None if last is None else getattr(last, key)

    def mean(key: str) -> float | None:
        return float(np.mean([getattr(s, key) for s in steps])) if steps else None

    return {
        "method": log.method,
        "seed": log.seed,
        "trial": log.trial,
        "steps": len(steps),
        "terminated": reason,
        **{f"final_{k}": final(k) for k in METRIC_KEYS},
        "displacement_m": last.displacement_m if last else 0.0,
        "num_pushes": len(pushes),
        "collision": any(s.events is not None and s.events.collision for s in pushes),
        "view_selection_s": mean("view_selection_s"),
        "push_selection_s": float(np.mean(push_times)) if push_times else None,
        "iteration_s": mean("iteration_s"),
    }
