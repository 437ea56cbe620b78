"""Results folders for the report's tests, in the files `mem eval-planning` writes: the suite's
suite.json, and per episode the steps.jsonl of `StepRecord`s and the summary.json of
`planning.loop.summarize` (`planning_eval.write_episode`), with map metrics chosen by hand."""

from __future__ import annotations

from pathlib import Path

from mem_maniskill.eval.planning_eval import EpisodeResult, write_episode
from mem_maniskill.eval.suite import EpisodeKey, Suite
from mem_maniskill.fileio import write_json_atomic
from mem_maniskill.planning.loop import EpisodeLog, summarize
from mem_maniskill.planning.pushes import Push
from mem_maniskill.planning.records import PushEvents, StepRecord


def step(k: int, kind: str, sem: float, occ: float = 0.7, moved: float = 0.0) -> StepRecord:
    """Step `k` (1-based): a view or an executed push (an object falls at step 4), with its map
    metrics and the objects' displacement so far (`moved`, m)."""
    push = Push((0.0, 0.7), (1.0, 0.0), 0.1) if kind == "push" else None
    events = PushEvents(True, 0.1, [3] if k == 4 else [], [], "ok") if push else None
    return StepRecord(
        step=k, kind=kind, vig_nbv=100.0, vig_best_view=None, vig_push=[], push_candidates=0,
        certainty=0.5, displacement_m=moved, view_selection_s=0.1,
        push_selection_s=0.2 if push else None, iteration_s=0.3, push=push, events=events,
        occ_miou=occ, sem_miou=sem, sem_miou_gt=sem, occ_ece=0.0, sem_ece=0.0,
    )  # fmt: skip


def write_folder(out: Path, suite: Suite, episodes: dict[EpisodeKey, list[StepRecord]]) -> Path:
    """A results folder of `suite` holding `episodes` (key -> steps)."""
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "suite.json", suite.to_json())
    for key, steps in episodes.items():
        log = EpisodeLog(key.seed, key.method, key.trial, steps)
        summary = summarize(log, "budget")
        write_episode(out, EpisodeResult(key, steps, summary, 1.0, "test"), {"method": key.method})
    return out


BUDGET = 12
SEEDS = [200013, 200018, 200020]
SUITE = Suite("tiny", ("pomdp-cnabu-view", "pomdp-cnabu-push"), SEEDS, trials=2, budget=BUDGET)


def view_only(seed_index: int) -> list[StepRecord]:
    """A view-only episode whose map improves every step."""
    base = 0.3 + 0.05 * seed_index
    return [step(k, "view", base + 0.02 * k, 0.6 + 0.01 * k) for k in range(1, BUDGET + 1)]


def pushing(seed_index: int) -> list[StepRecord]:
    """The view-only episode with a push at step 4 that costs 0.1 sem. mIoU at once and
    recovers to +0.04 (over the step before it) three views later; better at the end on
    the first two scenes, worse on the third."""
    steps = view_only(seed_index)
    before = steps[2].sem_miou
    sems = {4: before - 0.1, 5: before - 0.05, 6: before, 7: before + 0.04}
    final = 0.05 if seed_index < 2 else -0.03
    out = []
    for s in steps:
        sem = sems.get(s.step, s.sem_miou + (final if s.step > 7 else 0.0))
        kind, moved = ("push" if s.step == 4 else "view"), (0.04 if s.step >= 4 else 0.0)
        out.append(step(s.step, kind, round(sem, 4), s.occ_miou, moved))
    return out


def tiny_folder(out: Path) -> Path:
    """`SUITE` with all its episodes: 3 scenes x 12 actions, 2 trials of the pushing method
    and one of the view ranking (it makes no random choices)."""
    episodes = {}
    for i, seed in enumerate(SEEDS):
        episodes[EpisodeKey("pomdp-cnabu-view", seed, 0)] = view_only(i)
        for trial in range(2):
            episodes[EpisodeKey("pomdp-cnabu-push", seed, trial)] = pushing(i)
    return write_folder(out, SUITE, episodes)
