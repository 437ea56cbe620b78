"""Typed records of a mapping episode: one `StepRecord` per step, one line of steps.jsonl.

`StepRecord.to_json` writes the keys the episode files have always had (and in that order),
so steps.jsonl files written before the record was typed read back with `from_json`.
Values are rounded when a record is made: the record is what the log holds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

from mem_maniskill.planning.pushes import Push

METRIC_KEYS = ("occ_miou", "sem_miou", "sem_miou_gt", "occ_ece", "sem_ece")
"""Map metrics of a step (`mapping.metrics.map_metrics`), present when the episode is scored."""
TIMING_KEYS = ("view_selection_s", "push_selection_s", "iteration_s")
"""Wall-clock fields: the only ones two runs of the same episode may differ in."""


@dataclass(frozen=True)
class PushEvents:
    """What an executed push did: `moved_m` summed over the objects, slot indices of those that
    fell or tipped, and the planner's reason (executed or why not)."""

    executed: bool
    moved_m: float
    fell: list[int]
    tipped: list[int]
    reason: str

    @property
    def collision(self) -> bool:
        """An object fell, tipped or left the board (the paper's collision)."""
        return bool(self.fell or self.tipped)


@dataclass
class StepRecord:
    """One step of a mapping episode: the action, the gains it was chosen on, the map quality
    after it (when scored against the ground truth) and the time it took."""

    step: int
    kind: Literal["view", "push"]
    vig_nbv: float
    vig_best_view: float | None
    vig_push: list[float]
    push_candidates: int
    certainty: float
    displacement_m: float
    view_selection_s: float
    push_selection_s: float | None
    iteration_s: float
    position: list[float] | None = None
    """A view step's camera position and look-at target (m)."""
    target: list[float] | None = None
    view_index: int | None = None
    """The view's index in the fixed set (None: a view of the continuous action space)."""
    view_tries: int | None = None
    reached: bool = True
    """False for a failed attempt: no candidate was reachable, so the arm stayed and nothing
    was observed; `position` and `target` are the proposer's own view (RL methods only)."""
    push: Push | None = None
    """A push step's stroke; its `events` say what it did."""
    events: PushEvents | None = None
    occ_miou: float | None = None
    """Map metrics after the step (`METRIC_KEYS`); None when the episode is not scored."""
    sem_miou: float | None = None
    sem_miou_gt: float | None = None
    occ_ece: float | None = None
    sem_ece: float | None = None
    vig_two_views: float | None = None
    """The view-then-view gain a push was compared with (`SelectorConfig.rule="two-step"`);
    None under the paper's rule."""
    fall_risk: list[float] | None = None
    """The push candidates' estimated fall risks (`SelectorConfig.fall_risk_weight` > 0);
    None when not weighed."""
    push_vetoed: int | None = None
    """How many of the pushes the selector would make were not, because their rollout on the
    map made an object fall, tip or come to the front edge (`EpisodeConfig.rollout_veto`);
    the step made the next one (`veto_next`) or its view; None when not checked."""

    def __post_init__(self) -> None:
        if self.kind not in ("view", "push"):
            raise ValueError(f"kind={self.kind!r}: allowed 'view', 'push'")
        if (self.kind == "push") != (self.push is not None):
            raise ValueError(f"step {self.step}: a push record needs `push`, a view none")

    @property
    def scored(self) -> bool:
        return self.occ_miou is not None

    def to_json(self) -> dict:
        """The steps.jsonl line (a JSON-able dict)."""
        out: dict = {"step": self.step, "kind": self.kind}
        if self.push is None:
            out |= {
                "position": self.position,
                "target": self.target,
                "view_index": self.view_index,
                "view_tries": self.view_tries,
                **({} if self.reached else {"reached": False}),
            }
        else:
            p = self.push
            out["push"] = {
                "start": list(p.start),
                "direction": list(p.direction),
                "length": p.length,
            }
        out |= {
            "vig_nbv": self.vig_nbv,
            "vig_best_view": self.vig_best_view,
            "vig_push": self.vig_push,
            **({} if self.vig_two_views is None else {"vig_two_views": self.vig_two_views}),
            **({} if self.fall_risk is None else {"fall_risk": self.fall_risk}),
            **({} if self.push_vetoed is None else {"push_vetoed": self.push_vetoed}),
            "push_candidates": self.push_candidates,
            **({k: getattr(self, k) for k in METRIC_KEYS} if self.scored else {}),
            "certainty": self.certainty,
            "displacement_m": self.displacement_m,
            "events": {} if self.events is None else asdict(self.events),
        }
        return out | {k: getattr(self, k) for k in TIMING_KEYS}

    @classmethod
    def from_json(cls, d: dict) -> StepRecord:
        """A record from a steps.jsonl line; a missing key is a ValueError naming it."""
        need = ("step", "kind", "vig_nbv", "vig_push", "push_candidates", "certainty")
        need += ("displacement_m", "view_selection_s", "iteration_s")
        missing = [k for k in need if k not in d]
        if missing:
            raise ValueError(f"step record: missing keys {missing}")
        p = d.get("push")
        return cls(
            step=int(d["step"]),
            kind=d["kind"],
            vig_nbv=d["vig_nbv"],
            vig_best_view=d.get("vig_best_view"),
            vig_push=list(d["vig_push"]),
            push_candidates=int(d["push_candidates"]),
            certainty=d["certainty"],
            displacement_m=d["displacement_m"],
            view_selection_s=d["view_selection_s"],
            push_selection_s=d.get("push_selection_s"),
            iteration_s=d["iteration_s"],
            position=d.get("position"),
            target=d.get("target"),
            view_index=d.get("view_index"),
            view_tries=d.get("view_tries"),
            reached=bool(d.get("reached", True)),
            push=None
            if p is None
            else Push(tuple(p["start"]), tuple(p["direction"]), float(p["length"])),
            events=PushEvents(**d["events"]) if d.get("events") else None,
            **{k: d.get(k) for k in METRIC_KEYS},
            vig_two_views=d.get("vig_two_views"),
            fall_risk=d.get("fall_risk"),
            push_vetoed=d.get("push_vetoed"),
        )
