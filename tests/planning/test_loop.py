"""The mapping loop: every method runs on the real task; the selector pushes when told to."""

import json
from dataclasses import replace

import pytest
import torch

from mem_maniskill.envs.config import WristCamera
from mem_maniskill.envs.rollout import PushRollout
from mem_maniskill.eval.episode import scored_episode
from mem_maniskill.geometry.camera import look_at_pose
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.geometry.views import fixed_views
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.post_push import PostPushGate, PostPushTrack
from mem_maniskill.planning import loop
from mem_maniskill.planning.approach import ApproachConfig
from mem_maniskill.planning.loop import (
    METHODS,
    EpisodeConfig,
    get_method,
    map_certainty,
    run_episode,
)
from mem_maniskill.planning.proposers import two_step_values
from mem_maniskill.planning.pushes import RandomPushConfig
from mem_maniskill.planning.records import StepRecord
from mem_maniskill.planning.selector import SelectorConfig
from mem_maniskill.planning.vig import VIGConfig, vig, visibility

SEED = 200003


def _fast(**selector) -> EpisodeConfig:
    """Sparse rays (every 32nd pixel of 320x240): the same code, a fraction of the time."""
    rays = VIGConfig(stride=32)
    selector = SelectorConfig(vig=rays, **selector)
    # The post-push map as the push model leaves it (gated): no rollout, no forgetting, no
    # look on the way out, every chosen push executed.
    return EpisodeConfig(
        view_vig=rays,
        selector=selector,
        post_push_belief="gated",
        rollout_veto=False,
        post_push_forget=None,
        post_push_look=False,
    )


@pytest.mark.parametrize(
    "method",
    # The privileged oracle variants differ only after a push: test_post_push_beliefs_...
    [name for name, m in METHODS.items() if not m.post_push_oracle],
)
def test_each_method_runs_a_few_steps(shelf_env, nbv_policy, method):
    cfg = replace(_fast(), policy=nbv_policy, privileged_policy=nbv_policy)
    log = scored_episode(SEED, method, budget=3, config=cfg, env=shelf_env)
    assert [s.step for s in log.steps] == [1, 2, 3]
    s = log.summary
    assert s["method"] == method and s["steps"] == 3 and s["terminated"] == "budget"
    assert 0.3 < s["final_occ_miou"] <= 1 and 0.05 < s["final_sem_miou"] <= 1
    assert s["iteration_s"] >= s["view_selection_s"] > 0
    for step in log.steps:
        assert step.kind in ("view", "push")
        line = json.loads(json.dumps(step.to_json()))  # one steps.jsonl line each
        assert StepRecord.from_json(line) == step
    if METHODS[method].pushes == "none":
        assert s["push_selection_s"] is None and s["num_pushes"] == 0
    else:
        # pushes are sampled on the belief of a real view (step 2), never on the last action
        assert log.steps[1].push_selection_s is not None
        assert log.steps[-1].push_selection_s is None and log.steps[-1].kind == "view"
    # views are informative: the map gets better than the prior's
    assert log.steps[-1].sem_miou > 0.1


def _untimed(step: StepRecord) -> StepRecord:
    return replace(step, view_selection_s=0.0, push_selection_s=None, iteration_s=0.0)


def test_only_seeded_methods_depend_on_the_trial(shelf_env):
    """The POMDP view ranking makes no random choice: trial 1 of a scene is trial 0's
    episode (so suites run it once, `Method.seeded`); random views differ by trial."""
    assert [m for m, spec in METHODS.items() if not spec.seeded] == ["pomdp-cnabu-view"]
    for method, same in (("pomdp-cnabu-view", True), ("random-view", False)):
        logs = [scored_episode(SEED, method, 2, _fast(), shelf_env, trial=t) for t in (0, 1)]
        steps = [[_untimed(s) for s in log.steps] for log in logs]
        assert (steps[0] == steps[1]) == same, method


def _unchanged(before: Belief, after: Belief) -> float:
    """The fraction of columns whose Beta and Dirichlet parameters are exactly as before."""
    same = (after.alpha == before.alpha).all(-1) & (after.lam == before.lam).all(1)
    return float(same.float().mean())


def _beliefs_around_the_push(env, method: str, cfg: EpisodeConfig):
    """(log, the map before the episode's first push, the map after it)."""
    maps = []
    log = scored_episode(
        SEED, method, 3, cfg, env, on_step=lambda ctx: maps.append(ctx.belief.clone())
    )
    k = [s.kind for s in log.steps].index("push")
    return log, maps[k - 1], maps[k]


def test_push_is_chosen_when_the_view_margin_is_tiny(shelf_env):
    cfg = _fast(delta_view=1e-6, push_candidates=2)
    cfg = replace(cfg, post_push_belief="model")
    log, before, after = _beliefs_around_the_push(shelf_env, "pomdp-cnabu-informed", cfg)
    assert _unchanged(before, after) < 0.05  # the network's map changes nearly every column
    kinds = [s.kind for s in log.steps]
    assert kinds[0] == "view"  # nothing to push on the prior belief
    assert kinds[-1] == "view" and log.steps[-1].push_selection_s is None  # budget's last
    pushes = [s for s in log.steps if s.kind == "push"]
    assert pushes, kinds
    p = pushes[0]
    assert p.push_candidates >= 1 and max(p.vig_push) > 1e-6 * p.vig_best_view
    # the decision uses the best fixed view's gain, at least that of the proposed view
    assert p.vig_best_view >= p.vig_nbv - 1e-3
    push = shelf_env.unwrapped.push_config
    assert push.min_length <= p.push.length <= push.max_length
    assert log.summary["num_pushes"] == len(pushes)
    assert log.summary["displacement_m"] == pytest.approx(
        sum(s.events.moved_m for s in pushes), abs=1e-3
    )
    assert log.summary["displacement_m"] > 0.01  # the pushed object moved

    # Forgetting the changed columns: the same decisions up to the push, a less certain map
    # after it (the columns the push CNABU expects to change are back at the prior).
    forget = replace(cfg, post_push_forget=0.5)
    again = scored_episode(SEED, "pomdp-cnabu-informed", budget=3, config=forget, env=shelf_env)
    k = kinds.index("push")
    assert [s.kind for s in again.steps[: k + 1]] == kinds[: k + 1]
    assert again.steps[k].push == log.steps[k].push
    assert again.steps[k].certainty < log.steps[k].certainty - 1e-3


def test_tracking_places_the_objects_in_the_frame_on_the_way_out(shelf_env, monkeypatch):
    """With tracking the push is the same (candidates are scored without the frame); the
    frame is tracked in before it is fused, and the objects it places change the map."""
    cfg = replace(
        _fast(delta_view=1e-6, push_candidates=2), post_push_forget=0.3, post_push_look=True
    )
    log, _, after = _beliefs_around_the_push(shelf_env, "pomdp-cnabu-informed", cfg)
    calls, real = [], loop.tracked_belief

    def spy(before, base, evidence, stroke, grid, track):
        out, report = real(before, base, evidence, stroke, grid, track)
        calls.append((before.clone(), evidence, report))
        return out, report

    monkeypatch.setattr(loop, "tracked_belief", spy)
    tracked = replace(cfg, post_push_track=PostPushTrack(enabled=True))
    log_t, before_t, after_t = _beliefs_around_the_push(shelf_env, "pomdp-cnabu-informed", tracked)
    k = [s.kind for s in log.steps].index("push")
    assert log_t.steps[k].push == log.steps[k].push
    assert len(calls) == 1
    pre, evidence, report = calls[0]
    assert torch.equal(pre.alpha, before_t.alpha)  # tracked from the pre-push map
    assert evidence.occupied.any() and (evidence.semantic >= 0).any()  # a real frame
    assert any(r.tracked for r in report)
    assert not torch.equal(after_t.alpha, after.alpha)


def test_post_push_beliefs_gated_and_oracle(shelf_env):
    """Gated: the map after the push keeps the pre-push belief exactly wherever the push
    cannot reach. Oracle (privileged analysis): scored as gated, so the same push; its map is
    the pre-push map moved by the true motions, at least as good against the scene after it."""
    gated = replace(_fast(delta_view=1e-6, push_candidates=2), post_push_belief="gated")
    log, before, after = _beliefs_around_the_push(shelf_env, "pomdp-cnabu-informed", gated)
    assert _unchanged(before, after) > 0.6
    oracle, before_o, after_o = _beliefs_around_the_push(
        shelf_env, "pomdp-cnabu-informed-oracle", gated
    )
    k = [s.kind for s in log.steps].index("push")
    assert oracle.steps[k].push == log.steps[k].push and torch.equal(before_o.alpha, before.alpha)
    assert _unchanged(before_o, after_o) > 0.6 and not torch.equal(after_o.alpha, after.alpha)
    assert oracle.steps[k].sem_miou > log.steps[k].sem_miou
    assert oracle.steps[k].occ_miou > log.steps[k].occ_miou


def test_the_rollout_moves_the_maps_objects_by_the_executed_push(shelf_env, monkeypatch):
    """Rollout: scored as gated, so the same push; after it the map is the pre-push map with
    the objects the simulated push moved carried along (once, on the executed stroke), the
    rest of the map exactly as it was."""
    gated = replace(_fast(delta_view=1e-6, push_candidates=2), post_push_belief="gated")
    log, before, after = _beliefs_around_the_push(shelf_env, "pomdp-cnabu-informed", gated)
    calls, real = [], loop.rollout_post_push_belief

    def spy(before, grid, swept, task, push, cfg):
        calls.append(swept)
        return real(before, grid, swept, task, push, cfg)

    monkeypatch.setattr(loop, "rollout_post_push_belief", spy)
    rollout = replace(gated, post_push_belief="rollout")
    rolled, before_r, after_r = _beliefs_around_the_push(shelf_env, "pomdp-cnabu-informed", rollout)
    k = [s.kind for s in log.steps].index("push")
    push = rolled.steps[k].push
    assert push == log.steps[k].push and torch.equal(before_r.alpha, before.alpha)
    assert len(calls) == 1 and calls[0].start == pytest.approx(push.start, abs=0.02)
    assert 0.6 < _unchanged(before_r, after_r) < 1.0 and not torch.equal(after_r.alpha, after.alpha)


def test_a_push_whose_rollout_knocks_an_object_over_is_vetoed(shelf_env, monkeypatch):
    """`rollout_veto`: the chosen push is rolled out on the map first; where an object falls
    there, the step takes its view (recorded as one push vetoed), or with `veto_next` the
    next-best push above the bar; else the push goes ahead as without the check."""
    cfg = replace(_fast(delta_view=1e-6, push_candidates=2), rollout_veto=True)
    plain = scored_episode(
        SEED, "pomdp-cnabu-informed", 3, replace(cfg, rollout_veto=False), shelf_env
    )
    k = [s.kind for s in plain.steps].index("push")
    checked = []

    def falls(boxes, swept, task, push, rollout, verdict):
        checked.append(swept)
        return torch.full((len(boxes),), verdict(len(checked)))

    monkeypatch.setattr(loop, "rollout_falls", lambda *a: falls(*a, verdict=lambda n: False))
    ok = scored_episode(SEED, "pomdp-cnabu-informed", 3, cfg, shelf_env)
    assert ok.steps[k].push == plain.steps[k].push and ok.steps[k].push_vetoed == 0
    assert len(checked) >= 1
    monkeypatch.setattr(loop, "rollout_falls", lambda *a: falls(*a, verdict=lambda n: True))
    vetoed = scored_episode(SEED, "pomdp-cnabu-informed", 3, cfg, shelf_env)
    assert vetoed.steps[k].kind == "view" and vetoed.steps[k].push_vetoed == 1
    assert plain.steps[k].push_vetoed is None

    # veto_next: the best push of step k is vetoed, the next one above the bar is made.
    checked.clear()
    nxt = replace(cfg, veto_next=True)
    monkeypatch.setattr(loop, "rollout_falls", lambda *a: falls(*a, verdict=lambda n: n == 1))
    second = scored_episode(SEED, "pomdp-cnabu-informed", 3, nxt, shelf_env)
    step = second.steps[k]
    assert step.kind == "push" and step.push_vetoed == 1 and step.push != plain.steps[k].push
    assert len(checked) == 2


def test_a_look_on_the_way_out_updates_the_map_after_the_push(shelf_env):
    """`post_push_look`: the same push (candidates are scored without the look), then the
    frame where the arm leaves the shelf is fused into the post-push map."""
    gated = replace(_fast(delta_view=1e-6, push_candidates=2), post_push_belief="gated")
    log, _, after = _beliefs_around_the_push(shelf_env, "pomdp-cnabu-informed", gated)
    look = replace(gated, post_push_look=True)
    seen, before, after_look = _beliefs_around_the_push(shelf_env, "pomdp-cnabu-informed", look)
    k = [s.kind for s in log.steps].index("push")
    assert seen.steps[k].push == log.steps[k].push
    assert EpisodeConfig().post_push_look and EpisodeConfig().post_push_forget == 0.3
    assert seen.steps[k].certainty > log.steps[k].certainty + 1e-3
    change = (after_look.occupancy_prob() - after.occupancy_prob()).abs()
    assert float(change.amax()) > 0.3  # the frame's evidence, not the network's drift


def test_two_step_value_adds_the_best_second_view():
    shelf = ShelfGeometry()
    grid = GridSpec.preset("coarse", shelf.interior_min)
    p = torch.full(grid.shape, 0.5)
    p[:, 15:20, :10] = 0.95  # a wall of boxes across the middle
    pos, tgt = fixed_views(shelf)
    poses = look_at_pose(pos, tgt)[::30]
    cfg = VIGConfig(camera=WristCamera(), stride=32)  # the sensor's 640 x 480
    g1, value = two_step_values(p, poses, grid, cfg, lookahead=True)
    assert torch.allclose(g1, vig(p[None], poses, grid, cfg)[0], rtol=1e-4)
    first = int(value.argmax())
    known = visibility(p, poses[first : first + 1], grid, cfg)
    second = vig(p[None], poses, grid, cfg, known=known)[0]
    second[first] = float("-inf")
    assert float(value[first]) == pytest.approx(float(g1[first] + second.max()), rel=1e-4)
    assert (value >= g1 - 1e-3).all()
    g1b, vb = two_step_values(p, poses, grid, cfg, lookahead=False)
    assert torch.equal(g1b, vb)


def test_certainty_and_bad_inputs():
    grid = GridSpec.preset("coarse", ShelfGeometry().interior_min)
    b = Belief.prior(grid, 15)
    threshold = EpisodeConfig().certain_threshold
    assert map_certainty(b, threshold) == 0.0
    b.beta[:] = 50.0
    assert map_certainty(b, threshold) == 1.0
    with pytest.raises(ValueError, match="method='nbv'.*random-view"):
        get_method("nbv")
    with pytest.raises(ValueError, match="budget"):
        scored_episode(SEED, "random-view", budget=0)  # before an env is made
    with pytest.raises(ValueError, match="seed=-5"):
        scored_episode(-5, "random-view")
    with pytest.raises(ValueError, match="delta_view"):
        EpisodeConfig(selector=SelectorConfig(delta_view=0)).validate()
    with pytest.raises(ValueError, match=r"certain_threshold=0: allowed \(0, 1\]"):
        EpisodeConfig(certain_threshold=0).validate()
    with pytest.raises(ValueError, match="random_push.max_tries=0"):
        EpisodeConfig(random_push=RandomPushConfig(max_tries=0)).validate()
    with pytest.raises(ValueError, match="post_push_forget=1.0"):
        EpisodeConfig(post_push_forget=1.0).validate()
    allowed = "allowed model, gated, rollout, oracle"
    with pytest.raises(ValueError, match=f"post_push_belief='true': {allowed}"):
        EpisodeConfig(post_push_belief="true").validate()
    with pytest.raises(ValueError, match="post_push_rollout.members=0"):
        EpisodeConfig(post_push_rollout=PushRollout(members=0)).validate()
    with pytest.raises(ValueError, match=r"post_push_gate.soften=1.5: allowed \[0, 1\]"):
        EpisodeConfig(post_push_gate=PostPushGate(soften=1.5)).validate()
    with pytest.raises(ValueError, match="post_push_track.enabled=True: needs post_push_look"):
        EpisodeConfig(post_push_track=PostPushTrack(enabled=True), post_push_look=False).validate()
    with pytest.raises(ValueError, match="approach.max_cells=-1"):
        EpisodeConfig(approach=ApproachConfig(max_cells=-1)).validate()
    with pytest.raises(ValueError, match="unshown_classes='all': allowed prior, learned"):
        EpisodeConfig(unshown_classes="all").validate()
    assert METHODS["pomdp-cnabu-push-oracle"].post_push_oracle
    assert not any(m.post_push_oracle for n, m in METHODS.items() if "oracle" not in n)
    with pytest.raises(ValueError, match="vig_weight='gini': allowed entropy, information"):
        EpisodeConfig(vig_weight="gini").validate()


def test_selector_prefers_the_view_unless_a_push_wins_by_delta_view():
    from mem_maniskill.geometry.push import PushConfig
    from mem_maniskill.planning.pushes import Push
    from mem_maniskill.planning.selector import ActionSelector, PushOption

    shelf = ShelfGeometry()
    grid = GridSpec.preset("coarse", shelf.interior_min)
    sel = ActionSelector(shelf, grid, None, PushConfig())
    b = Belief.prior(grid, 15)
    none = torch.zeros(1, *grid.shape[:2])
    push = Push((0.0, 0.7), (0.0, 1.0), 0.1)
    opts = [PushOption(push, b, g, 0, none) for g in (150.0, 250.0)]
    assert sel.choose(100.0, []) is None
    assert sel.choose(100.0, opts[:1]) is None  # 100 * 2 > 150: the view
    assert sel.choose(100.0, opts) is opts[1]  # 250 > 200: the best push
    with pytest.raises(RuntimeError, match="manipulation CNABU"):
        sel.evaluate_pushes(b, [opts[0].push])


def test_rl_methods_need_their_policy_file(shelf_env, tmp_path):
    cfg = replace(_fast(), policy=tmp_path / "none.zip")
    with pytest.raises(FileNotFoundError, match="none.zip"):
        run_episode(shelf_env, SEED, "rl-cnabu-view", budget=1, config=cfg)


def test_an_rl_step_with_no_reachable_view_is_a_failed_attempt(shelf_env, nbv_policy, monkeypatch):
    """When no candidate is reachable, an RL episode goes on as MEM-ShelfNBV-v1 does (the
    step counts, the arm stays, nothing is observed, the map is unchanged); Random-View's and
    POMDP's episodes end there (`no_feasible_action`)."""
    from mem_maniskill.envs.motion import ArmMove

    cfg = replace(_fast(), policy=nbv_policy, view_tries=2)
    u = shelf_env.unwrapped
    real = u.plan_camera_move
    calls = {"n": 0}

    def only_the_first(position, target, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 1:
            return real(position, target, *args, **kwargs)
        return ArmMove(False, "collision:top_board", torch.zeros(1, 6), torch.eye(4))

    monkeypatch.setattr(u, "plan_camera_move", only_the_first)
    log = scored_episode(SEED, "rl-cnabu-view", budget=3, config=cfg, env=shelf_env)
    assert log.summary["terminated"] == "budget" and log.summary["steps"] == 3
    assert [s.reached for s in log.steps] == [True, False, False]
    assert [s.view_tries for s in log.steps] == [1, 2, 2]
    assert log.steps[2].sem_miou == log.steps[1].sem_miou == log.steps[0].sem_miou
    line = json.loads(json.dumps(log.steps[1].to_json()))
    assert line["reached"] is False and StepRecord.from_json(line) == log.steps[1]
    assert "reached" not in log.steps[0].to_json()  # reached views' lines are as before
    for method in ("random-view", "pomdp-cnabu-view"):
        calls["n"] = 0
        log = scored_episode(SEED, method, budget=3, config=cfg, env=shelf_env)
        assert log.summary["terminated"] == "no_feasible_action" and len(log.steps) == 1
