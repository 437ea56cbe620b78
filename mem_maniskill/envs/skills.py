"""Skills of MEM-Shelf-v1: camera moves and pushes, planned and executed through `env.step`.

A skill is a sequence of control steps, like ManiSkill's motion-planning solutions: it plans a
collision-checked joint path (`envs.motion`, `envs.pushing`) and drives the arm along it with
absolute joint targets (`pd_joint_pos`), one `env.step` per control step, so `elapsed_steps`,
TimeLimit and wrappers such as RecordEpisode see every step (pass the wrapped env as
`step_env`). The task (`MEMShelfEnv`) exposes each skill as a method of the same name; `env`
is that task, unwrapped (typed by its ManiSkill base so that the skills sit below the task).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gymnasium as gym
import torch
from mani_skill.envs.sapien_env import BaseEnv

from mem_maniskill.envs import pushing
from mem_maniskill.envs.motion import ArmMove, CollisionCheck
from mem_maniskill.envs.pushing import PushPlan, PushProblem, PushResult
from mem_maniskill.geometry.push import validate_push

OnStep = Callable[[int], object] | None
"""Called with the control step's index after each control step (e.g. for video frames)."""


# ---------------------------------------------------------------------- driving the arm
def drive(env: BaseEnv, qpos: torch.Tensor, step_env: gym.Env | None = None) -> None:
    """One control step towards absolute joint targets [B, 6] (`pd_joint_pos`)."""
    if env.control_mode != "pd_joint_pos":
        raise ValueError(
            f"control_mode={env.control_mode!r}: camera moves and pushes drive "
            "'pd_joint_pos' targets"
        )
    (env if step_env is None else step_env).step(qpos)


def track(
    env: BaseEnv,
    paths: list[torch.Tensor],
    on_step: OnStep = None,
    step_env: gym.Env | None = None,
) -> None:
    """Drive each env's joint path [T_i, 6] (one control step per waypoint), then hold the
    last waypoints until every joint is within `settle_tolerance` of its target."""
    cfg = env.motion_config
    goal = torch.stack([p[-1] for p in paths]).to(env.device)
    longest = max(len(p) for p in paths)
    k = 0
    for k in range(1, longest):
        q = torch.stack([p[min(k, len(p) - 1)] for p in paths]).to(env.device)
        drive(env, q, step_env)
        if on_step is not None:
            on_step(k)
    for h in range(cfg.max_settle_steps):
        error = (env.agent.robot.get_qpos() - goal).abs().max()
        if float(error) < cfg.settle_tolerance:
            break
        drive(env, goal, step_env)
        if on_step is not None:
            on_step(k + 1 + h)


# ---------------------------------------------------------------------- camera
def plan_camera_move(
    env: BaseEnv, position, target, env_index: int = 0, check: CollisionCheck = "path"
) -> ArmMove:
    """Plan (not execute) a camera move of env `env_index` to look from position at target;
    `check`: what is collision-checked (`motion.CollisionCheck`, the exact path by default)."""
    qpos = env.agent.robot.get_qpos()[env_index]
    return env._planner.plan_look_at(
        qpos,
        torch.as_tensor(position),
        torch.as_tensor(target),
        env.collision_world(env_index),
        check,
    )


def move_camera(
    env: BaseEnv,
    position,
    target,
    on_waypoint: OnStep = None,
    step_env: gym.Env | None = None,
) -> list[ArmMove]:
    """Plan and execute camera moves for all envs (positions/targets [B, 3] or [3]).

    The PD joint controller tracks the collision-checked straight joint path, one control
    step (`env.step`) per waypoint, then holds the goal until the arm is still; objects are
    not touched. Infeasible envs hold their configuration. `step_env`: the wrapped env to
    step through (e.g. RecordEpisode), default `env`. `on_waypoint(k)` is called after each
    control step (e.g. to record a video frame).
    """
    pos = torch.as_tensor(position, dtype=torch.float32).reshape(-1, 3)
    tgt = torch.as_tensor(target, dtype=torch.float32).reshape(-1, 3)
    if pos.shape[0] != env.num_envs or tgt.shape[0] != env.num_envs:
        raise ValueError(
            f"position/target: need one row per env ({env.num_envs}), "
            f"got {pos.shape[0]}/{tgt.shape[0]}"
        )
    moves = [env.plan_camera_move(pos[i], tgt[i], i) for i in range(env.num_envs)]
    track(env, [m.path for m in moves], on_waypoint, step_env)
    return moves


# ---------------------------------------------------------------------- pushes
def push_problem(env: BaseEnv, env_index: int = 0, roll: int = 0) -> PushProblem:
    """The push-planning problem of env `env_index` in its current state: its arm
    configuration, obstacles, the task's tool and shelf, home as the transit's detour."""
    return PushProblem(
        env._planner,
        env.agent.robot.get_qpos()[env_index],
        env.collision_world(env_index),
        env._static_world,
        env.push_config,
        env.task_config.shelf,
        env.home_qpos()[0],
        roll,
    )


def plan_pushes(
    env: BaseEnv,
    start: Sequence,
    direction: Sequence,
    length: Sequence[float],
    env_index: int = 0,
    roll: int = 0,
) -> list[PushPlan]:
    """Plan (not execute) P candidate pushes of env `env_index` from its current state as
    one batch (P starts, directions (x, y) and lengths, tool roll 0: fingers side by side,
    90: stacked): each plan is the one the candidate gets alone."""
    cands = [_as_push(s, d, n) for s, d, n in zip(start, direction, length)]
    return pushing.plan_pushes(
        push_problem(env, env_index, roll),
        [c[0] for c in cands],
        [c[1] for c in cands],
        [c[2] for c in cands],
    )


def _as_push(start, direction, length) -> tuple[torch.Tensor, torch.Tensor, float]:
    """One candidate push as (start [2], direction [2]) float tensors and a float length."""
    return (
        torch.as_tensor(start, dtype=torch.float32),
        torch.as_tensor(direction, dtype=torch.float32),
        float(length),
    )


def pushes_feasible(
    env: BaseEnv,
    start: Sequence,
    direction: Sequence,
    length: Sequence[float],
    env_index: int = 0,
    roll: int = 0,
) -> list[bool]:
    """Whether each of P candidates has a feasible plan, the valid ones planned as one batch
    (`plan_pushes`); a candidate invalid as input (off the board, a zero direction, a length
    out of range: `validate_push`) is infeasible."""
    valid = []
    for s, d, n in zip(start, direction, length):
        try:
            validate_push(*_as_push(s, d, n), roll, env.push_config, env.task_config.shelf)
            valid.append(True)
        except ValueError:
            valid.append(False)
    keep = [i for i, v in enumerate(valid) if v]
    if not keep:
        return valid
    plans = env.plan_pushes(
        [start[i] for i in keep],
        [direction[i] for i in keep],
        [length[i] for i in keep],
        env_index,
        roll,
    )
    for i, plan in zip(keep, plans):
        valid[i] = plan.feasible
    return valid


def execute_push(
    env: BaseEnv,
    start,
    direction,
    length,
    on_step: OnStep = None,
    roll: int = 0,
    step_env: gym.Env | None = None,
) -> list[PushResult]:
    """Plan and execute one push per env (start/direction [B, 2] or [2], length [B] or float,
    the same tool roll for all).

    The PD joint controller tracks the collision-checked path to the pre-approach pose, then
    the in-shelf waypoints at the push speed, so what the tool touches on the way in and
    during the stroke is pushed for real (and counts in the displacement). Every control
    step is an `env.step` (of `step_env`, e.g. a RecordEpisode wrapper, if given).
    Infeasible envs hold still. `on_step(k)` is called after every control step (e.g. for
    video frames).
    """
    start = torch.as_tensor(start, dtype=torch.float32).reshape(-1, 2)
    direction = torch.as_tensor(direction, dtype=torch.float32).reshape(-1, 2)
    length = torch.as_tensor(length, dtype=torch.float32).reshape(-1).expand(start.shape[0])
    if start.shape[0] != env.num_envs or direction.shape[0] != env.num_envs:
        raise ValueError(f"start/direction: need one row per env ({env.num_envs})")
    plans = [
        env.plan_push(start[i], direction[i], float(length[i]), i, roll)
        for i in range(env.num_envs)
    ]
    before = env._object_raw_poses().clone()
    fell0, tipped0 = env.object_events()
    _push_transit(env, plans, on_step, step_env)
    _push_inside(env, plans, on_step, step_env)
    after = env._object_raw_poses()
    fell1, tipped1 = env.object_events()
    moved = (after[..., :2] - before[..., :2]).norm(dim=-1)
    results = []
    for i, p in enumerate(plans):
        n = len(env.shelf_scene.layouts[i])
        new_fell = (fell1[i] & ~fell0[i])[:n] & p.feasible
        new_tip = (tipped1[i] & ~tipped0[i])[:n] & p.feasible
        results.append(
            PushResult(
                p,
                p.feasible,
                moved[i, :n].cpu() * p.feasible,
                torch.nonzero(new_fell).flatten().tolist(),
                torch.nonzero(new_tip).flatten().tolist(),
                p.swept(env.push_config, env.task_config.shelf),
            )
        )
    return results


def _push_transit(
    env: BaseEnv, plans: list[PushPlan], on_step: OnStep, step_env: gym.Env | None
) -> None:
    """Each feasible env tracks its collision-checked path to the pre-approach pose."""
    q_now = env.agent.robot.get_qpos().clone()
    paths = [p.transit if p.feasible else q_now[i : i + 1] for i, p in enumerate(plans)]
    track(env, paths, on_step, step_env)


def _push_inside(
    env: BaseEnv, plans: list[PushPlan], on_step: OnStep, step_env: gym.Env | None
) -> None:
    """Drive the joint targets through the in-shelf waypoints at the push speed (physics)."""
    cfg = env.push_config
    per_wp = max(1, round(cfg.waypoint_spacing * env.control_freq / cfg.speed))
    longest = max((len(p.inside) for p in plans if p.feasible), default=0)
    prev = env.agent.robot.get_qpos().clone()
    for k in range(longest):
        target = prev.clone()
        for i, p in enumerate(plans):
            if p.feasible:
                target[i] = p.inside[min(k, len(p.inside) - 1)]
        for s in range(per_wp):
            drive(env, prev + (target - prev) * (s + 1) / per_wp, step_env)
            if on_step is not None:
                on_step(k)
        prev = target
        at_stroke_end = any(p.feasible and k == p.stroke[1] for p in plans)
        if at_stroke_end or k == longest - 1:
            for _ in range(cfg.settle_steps):
                drive(env, target, step_env)
