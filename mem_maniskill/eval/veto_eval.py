"""`mem eval-veto`: does the rollout veto foresee the pushes that knock objects over?

Per scene, the loop's own episode (POMDP-CNABU-View's views with the episode config's
models) maps the shelf; after every `every`-th view the informed and the random sampler each
propose their push candidates, as the loop proposes them. Each candidate is rolled out on
the map's boxes (`envs.rollout`: the nominal rollout and jittered members), judged by every
veto rule of the grid (members x front-edge margin), then executed in the scene, which says
whether an object fell or tipped, and the scene is put back (`restore_scene`) for the next.
A rule's recall is the share of falling pushes it vetoes, its false vetoes the share of the
others. Results go to one JSON file, written after each scene; a rerun resumes with the
scenes not there yet and refuses a file of other settings.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from tqdm import tqdm

from mem_maniskill.envs.rollout import map_boxes, member_motions, vetoed_by
from mem_maniskill.eval.belief_eval import parse_seeds
from mem_maniskill.fileio import config_json, output_lock, read_json, write_json_atomic
from mem_maniskill.mapping.ground_truth import Primitives
from mem_maniskill.planning.loop import Episode, EpisodeConfig, episode_seed, get_method
from mem_maniskill.planning.pushes import Push, RandomPushSampler

SAMPLERS = ("informed", "random")


@dataclass
class EvalVetoConfig:
    """`mem eval-veto`: recall and false vetoes of the rollout veto's rules on executed
    pushes of validation scenes."""

    seeds: str = "100000-100009"
    """Scenes, 'A-B' inclusive or 'A,B,C' (default: the first 10 val scenes)."""
    views: int = 12
    """Views of the episode per scene (POMDP-CNABU-View's choices)."""
    every: int = 3
    """Push candidates are proposed and executed after every this many views."""
    margins: tuple[float, ...] = (0.0, 0.01, 0.02, 0.03, 0.04)
    """Front-edge margins of the rules (`PushRollout.veto_margin`, m)."""
    members: tuple[int, ...] = (1, 4)
    """Rollouts a rule checks (`PushRollout.veto_members`)."""
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    """The models, samplers and rollout settings (its `post_push_rollout`, with each rule's
    margin and members)."""
    out: Path = Path("runs/eval_veto.json")
    """Per-scene results, written after each scene; scenes already there are skipped."""

    def validate(self) -> None:
        seeds = parse_seeds(self.seeds)
        twice = sorted({s for s in seeds if seeds.count(s) > 1})
        if twice:
            raise ValueError(f"seeds: {twice} listed more than once; list each once")
        if self.views < 1 or not 1 <= self.every <= self.views:
            raise ValueError(f"views={self.views}, every={self.every}: need 1 <= every <= views")
        if not self.margins or not self.members:
            raise ValueError("margins and members: need at least one value each")
        self.episode.validate()
        for m in self.margins:
            replace(self.episode.post_push_rollout, veto_margin=m).validate("margins: ")
        for k in self.members:
            replace(self.episode.post_push_rollout, veto_members=k).validate("members: ")

    def rules(self) -> list[str]:
        """The rules' names, as keys of each push's verdicts."""
        return [_rule(k, m) for k in self.members for m in self.margins]

    def identity(self) -> dict:
        """The settings results depend on: a resumed run must match them."""
        return {
            "views": self.views,
            "every": self.every,
            "margins": list(self.margins),
            "members": list(self.members),
            "episode": config_json(self.episode),
        }


def _rule(members: int, margin: float) -> str:
    return f"members={members},margin={margin:g}"


def eval_veto(cfg: EvalVetoConfig) -> dict:
    """Per-scene pushes with their verdicts and outcomes, and each rule's recall and false
    vetoes; resumes from and writes `cfg.out` after each scene."""
    from mem_maniskill.envs.shelf_env import make_shelf_env

    cfg.validate()
    path = Path(cfg.out)
    with output_lock(path.parent, f".{path.name}.lock"):
        previous = read_json(path) if path.is_file() else {}
        done = previous.get("scenes", {})
        if done and previous.get("settings") != cfg.identity():
            raise ValueError(f"out={path}: holds results made with other settings; use a new --out")
        ep = cfg.episode
        env = make_shelf_env(camera_width=ep.camera_width, camera_height=ep.camera_height)
        try:
            todo = [s for s in parse_seeds(cfg.seeds) if str(s) not in done]
            for seed in tqdm(todo, desc="eval-veto", unit="scene"):
                done[str(seed)] = _scene(env, seed, cfg)
                write_json_atomic(path, {"settings": cfg.identity(), "scenes": done})
        finally:
            env.close()
        result = {"settings": cfg.identity(), "scenes": done, "rules": veto_scores(done)}
        write_json_atomic(path, result)
    return result


def _scene(env, seed: int, cfg: EvalVetoConfig) -> list[dict]:
    """The scene's pushes: proposed after every `cfg.every`-th view, each judged by every
    rule and executed from the same state."""
    from mem_maniskill.envs.shelf_env import restore_scene

    env.reset(seed=seed)
    u = env.unwrapped
    ep = Episode(env, get_method("pomdp-cnabu-informed"), cfg.episode, episode_seed(seed, 0))
    samplers = {
        "informed": ep.sampler,
        "random": RandomPushSampler(ep.grid, cfg.episode.random_push, seed, u.push_config),
    }
    pushes = []
    for k in range(1, cfg.views + 1):
        view, _, _ = ep.pick_view()
        if view is None:
            break
        ep.execute_view(view, None)
        if k % cfg.every:
            continue
        state = u.get_state_dict()
        boxes = map_boxes(ep.belief, ep.grid, cfg.episode.post_push_rollout)
        for name, sampler in samplers.items():
            ep.sampler = sampler
            for push in ep.sample_pushes():
                verdicts = _verdicts(ep, boxes, push, cfg)
                res = u.execute_push(push.start, push.direction, push.length)[0]
                fell = bool(res.fell or res.tipped) if res.executed else None
                restore_scene(env, seed, state)
                pushes.append(
                    dict(view=k, sampler=name, push=_push_json(push), fell=fell, verdicts=verdicts)
                )
    return pushes


def _push_json(push: Push) -> dict:
    return {
        "start": [round(v, 4) for v in push.start],
        "direction": [round(v, 4) for v in push.direction],
        "length": round(push.length, 4),
    }


def _verdicts(ep: Episode, boxes: Primitives, push: Push, cfg: EvalVetoConfig) -> dict[str, bool]:
    """Every rule's verdict on `push` (True: vetoed) on the map's `boxes`, from one set of
    rollouts (the loop's rule, `vetoed_by`)."""
    task, push_cfg = ep.u.task_config, ep.u.push_config
    rollout = cfg.episode.post_push_rollout
    swept = push.predicted_swept(push_cfg, task.shelf)
    motions = member_motions(boxes, swept, task, push_cfg, rollout, max(cfg.members))

    def vetoed(members: int, margin: float) -> bool:
        rule = replace(rollout, veto_members=members, veto_margin=margin)
        return bool(vetoed_by(boxes, motions, task, rule).any())

    return {_rule(k, m): vetoed(k, m) for k in cfg.members for m in cfg.margins}


def veto_scores(scenes: dict[str, list[dict]]) -> dict[str, dict]:
    """Per rule and sampler ("all" too): falling pushes, how many the rule vetoed (recall),
    other pushes, how many it vetoed (false vetoes); pushes that were not executed are left
    out."""
    pushes = [p for ps in scenes.values() for p in ps if p["fell"] is not None]
    rules = list(pushes[0]["verdicts"]) if pushes else []
    out: dict[str, dict] = {}
    for rule in rules:
        row = {}
        for name in ("all", *SAMPLERS):
            mine = [p for p in pushes if name in ("all", p["sampler"])]
            falls = [p["verdicts"][rule] for p in mine if p["fell"]]
            clean = [p["verdicts"][rule] for p in mine if not p["fell"]]
            row[name] = {
                "falls": len(falls),
                "vetoed_falls": sum(falls),
                "recall": sum(falls) / len(falls) if falls else None,
                "others": len(clean),
                "vetoed_others": sum(clean),
                "false_veto": sum(clean) / len(clean) if clean else None,
            }
        out[rule] = row
    return out
