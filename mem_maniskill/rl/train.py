"""`mem train-nbv`: SAC (SB3's, with the update of `rl.sac.NBVSAC`) on MEM-ShelfNBV-v1.

Hyper-parameters come from a zoo-style YAML (`tasks/nbv_sac.yaml`: env ID -> SB3 arguments)
with single values overridden on the CLI. Environments run one per process (SubprocVecEnv,
forkserver); training scenes are drawn from the task's train split, evaluation uses the
first scenes of the val split with the deterministic policy (mean final mIoU after the
budget) and keeps the best model. OUT holds:
- `checkpoint/model.zip` (a policy file: tensors and a JSON header), `checkpoint/replay_buffer.npz`
  (arrays), `checkpoint/state.json`: written every `checkpoint_every` steps (atomically); a
  restarted run resumes from them (only the steps since the last checkpoint are lost) and
  refuses a checkpoint of other settings;
- `best_model.zip` (a policy file), `eval.json` (the evaluation curve), `tb/` (TensorBoard),
  `config.json`.
OUT is locked while a run writes it. Nothing a run reads is unpickled.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import yaml
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import SubprocVecEnv
from tqdm import tqdm

from mem_maniskill.envs.config import ShelfTaskConfig, tasks_dir
from mem_maniskill.envs.motion import CollisionCheck, check_collision_check
from mem_maniskill.fileio import output_lock, write_json_atomic
from mem_maniskill.rl.nbv_env import ENV_ID, NBVConfig
from mem_maniskill.rl.observation import REWARDS
from mem_maniskill.rl.policy import (
    NBVExtractor,
    PolicyFile,
    check_observation_space,
    read_policy,
    save_policy,
)
from mem_maniskill.rl.replay import load_replay_buffer, save_replay_buffer
from mem_maniskill.rl.sac import NBVSAC

REPLAY_BUFFER = "checkpoint/replay_buffer.npz"
"""A run's checkpointed replay buffer, in OUT."""


@dataclass
class SACOverrides:
    """CLI overrides of single hyper-parameters of the YAML (None: keep the file's)."""

    learning_rate: float | None = None
    buffer_size: int | None = None
    batch_size: int | None = None
    learning_starts: int | None = None
    gamma: float | None = None
    tau: float | None = None
    train_freq: int | None = None
    gradient_steps: int | None = None


@dataclass
class TrainNBVConfig:
    """`mem train-nbv`: train the next-best-view policy with SAC."""

    out: Path = Path("runs/nbv_sac")
    hyperparams: Path = field(default_factory=lambda: tasks_dir() / "nbv_sac.yaml")
    """Zoo-style YAML: `MEM-ShelfNBV-v1: {n_timesteps, policy, ..., env_kwargs}`."""
    total_steps: int | None = None
    """Environment steps in all (default: the YAML's n_timesteps)."""
    budget: int | None = None
    """Views per training episode (default: the YAML's env_kwargs.budget)."""
    reward: str | None = None
    """'uncertainty' or 'privileged' (default: the YAML's env_kwargs.reward)."""
    camera_check: CollisionCheck | None = None
    """What the training envs' camera moves are collision-checked at: 'path' (exact) or
    'goal' (the goal configuration only, faster; `NBVConfig.camera_check`). Default: the
    YAML's env_kwargs.camera_check, else 'path'. The evaluation env always checks the path."""
    sac: SACOverrides = field(default_factory=SACOverrides)
    num_envs: int = 1
    """Environment processes (SubprocVecEnv, forkserver)."""
    eval_every: int = 2000
    """Evaluate (and maybe save the best model) every this many steps."""
    eval_scenes: int = 3
    """First scenes of the val split used for evaluation."""
    checkpoint_every: int = 1000
    warm_start: Path | None = None
    """Another `train-nbv` OUT whose checkpointed replay buffer a fresh run starts from (same
    budget, reward and observation layout): SAC is off-policy, so transitions collected by an
    earlier run (e.g. with another network) stay valid training data."""
    init: Path | None = None
    """A saved policy (e.g. assets/weights/nbv_sac.zip or a run's best_model.zip) whose
    networks, optimizer states and entropy coefficient a fresh run starts from: fine-tuning,
    e.g. on longer episodes. The replay buffer starts empty (or from `warm_start`)."""
    seed: int = 0
    threads: int = 1
    """torch threads of the learner (and of each env process)."""
    device: str = "cpu"

    def validate(self) -> None:
        if self.num_envs < 1:
            raise ValueError(f"num_envs={self.num_envs}: must be >= 1")
        for name in ("eval_every", "eval_scenes", "checkpoint_every", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)}: must be >= 1")
        if self.reward is not None and self.reward not in REWARDS:
            raise ValueError(f"reward={self.reward!r}: allowed {', '.join(REWARDS)}")
        if self.camera_check is not None:
            check_collision_check(self.camera_check, "camera_check")
        if not Path(self.hyperparams).is_file():
            raise FileNotFoundError(f"hyperparams={self.hyperparams}: file not found")
        if self.warm_start is not None:
            for name in ("config.json", REPLAY_BUFFER):
                if not (Path(self.warm_start) / name).is_file():
                    pickled = (Path(self.warm_start) / "checkpoint/replay_buffer.pkl").is_file()
                    hint = " (its replay_buffer.pkl is a pickle, never read)" if pickled else ""
                    raise FileNotFoundError(f"warm_start={self.warm_start}: no {name}{hint}")
        if self.init is not None and not Path(self.init).is_file():
            raise FileNotFoundError(f"init={self.init}: file not found")


@dataclass
class Hyperparams:
    """The resolved settings of a run (YAML + overrides)."""

    n_timesteps: int
    policy: str
    sac: dict
    policy_kwargs: dict
    budget: int
    reward: str
    camera_check: CollisionCheck = "path"
    """Of the training envs (`NBVConfig.camera_check`)."""


ENV_KWARGS = ("budget", "reward", "camera_check")
"""The keys a YAML's env_kwargs may hold."""


def load_hyperparams(cfg: TrainNBVConfig) -> Hyperparams:
    """Read the YAML's entry for the env ID and apply the CLI overrides; unknown keys raise."""
    with open(cfg.hyperparams) as f:
        data = yaml.safe_load(f) or {}
    if ENV_ID not in data:
        raise ValueError(f"{cfg.hyperparams}: no entry '{ENV_ID}' (found {list(data)})")
    hp = dict(data[ENV_ID])
    env_kwargs = dict(hp.pop("env_kwargs", {}) or {})
    unknown_env = set(env_kwargs) - set(ENV_KWARGS)
    if unknown_env:
        raise ValueError(
            f"env_kwargs: unknown key(s) {sorted(unknown_env)}; allowed {', '.join(ENV_KWARGS)}"
        )
    n = int(hp.pop("n_timesteps", 0))
    policy = hp.pop("policy", "MultiInputPolicy")
    policy_kwargs = dict(hp.pop("policy_kwargs", {}) or {})
    allowed = set(inspect.signature(SAC.__init__).parameters) - {"self", "policy", "env"}
    unknown = set(hp) - allowed
    if unknown:
        raise ValueError(f"{cfg.hyperparams}: unknown SAC argument(s) {sorted(unknown)}")
    hp.update({k: v for k, v in dataclasses.asdict(cfg.sac).items() if v is not None})
    out = Hyperparams(
        n_timesteps=cfg.total_steps if cfg.total_steps is not None else n,
        policy=policy,
        sac=hp,
        policy_kwargs=policy_kwargs,
        budget=int(cfg.budget if cfg.budget is not None else env_kwargs.get("budget", 40)),
        reward=str(cfg.reward if cfg.reward is not None else env_kwargs.get("reward", REWARDS[0])),
        camera_check=cfg.camera_check or env_kwargs.get("camera_check", "path"),
    )
    if out.n_timesteps < 1:
        raise ValueError(f"n_timesteps={out.n_timesteps}: must be >= 1")
    if out.budget < 1:
        raise ValueError(f"budget={out.budget}: must be >= 1")
    if out.reward not in REWARDS:
        raise ValueError(f"reward={out.reward!r}: allowed {', '.join(REWARDS)}")
    check_collision_check(out.camera_check, "camera_check")
    return out


class SceneSeeds(gym.Wrapper):
    """Each reset without a seed draws the next scene from a seed range (train split)."""

    def __init__(self, env: gym.Env, seeds: range, rng_seed: int):
        super().__init__(env)
        self.seeds = seeds
        self.rng = np.random.default_rng(rng_seed)

    def reset(self, *, seed=None, options=None):
        if seed is None:
            seed = int(self.seeds[int(self.rng.integers(len(self.seeds)))])
        return self.env.reset(seed=seed, options=options)


def make_nbv_env(
    budget: int,
    reward: str,
    seeds: range | None = None,
    rng_seed: int = 0,
    camera_check: CollisionCheck = "path",
):
    """One CPU-sim NBV env in the standard Gymnasium API (unbatched numpy)."""
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    import mem_maniskill  # noqa: F401  (registers the env in a fresh worker process)

    nbv = NBVConfig(camera_check=camera_check)
    env = CPUGymWrapper(gym.make(ENV_ID, reward=reward, nbv_config=nbv, max_episode_steps=budget))
    return SceneSeeds(env, seeds, rng_seed) if seeds is not None else env


def _worker(hp: Hyperparams, seeds: range, rng_seed: int, threads: int):
    def make():
        torch.set_num_threads(threads)
        return make_nbv_env(hp.budget, hp.reward, seeds, rng_seed, hp.camera_check)

    return make


def replay_buffer_bytes(space: gym.spaces.Dict, n: int) -> int:
    """Memory of n transitions in SB3's DictReplayBuffer (obs and next obs stored apart)."""
    obs = sum(int(np.prod(s.shape)) * np.dtype(s.dtype).itemsize for s in space.values())
    return n * (2 * obs + 6 * 4 + 4 + 4 + 4)


def evaluate_policy_miou(model: SAC, env, seeds: list[int]) -> dict:
    """Mean final occupancy / semantic mIoU of the deterministic policy after the budget."""
    occ, sem, ret = [], [], []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, info = env.step(action)
            total += float(r)
            done = bool(term or trunc)
        occ.append(float(info["occ_miou"]))
        sem.append(float(info["sem_miou"]))
        ret.append(total)
    return {
        "occ_miou": float(np.mean(occ)),
        "sem_miou": float(np.mean(sem)),
        "return": float(np.mean(ret)),
    }


def _last_multiple(step: int, every: int) -> int:
    """The last multiple of `every` at or before `step`: where a periodic job last fell due."""
    return step - step % every


class _Progress(BaseCallback):
    """Progress bar, atomic checkpoints with the replay buffer, periodic evaluation."""

    def __init__(self, cfg: TrainNBVConfig, total: int, eval_env, eval_seeds, fingerprint):
        super().__init__()
        self.cfg, self.total = cfg, total
        self.eval_env, self.eval_seeds = eval_env, eval_seeds
        self.fingerprint = fingerprint
        self.ckpt = cfg.out / "checkpoint"
        self.curve_path = cfg.out / "eval.json"
        self.curve = json.loads(self.curve_path.read_text()) if self.curve_path.is_file() else []
        self.best = max((e["score"] for e in self.curve), default=-np.inf)
        self.last_ckpt = self.last_eval = 0
        self.bar: tqdm | None = None
        self.t0 = time.time()

    def _on_training_start(self) -> None:
        # On the interval grid, also after a resume: a run resumed at 1500 evaluates at 2000.
        self.last_eval = _last_multiple(self.num_timesteps, self.cfg.eval_every)
        self.last_ckpt = _last_multiple(self.num_timesteps, self.cfg.checkpoint_every)
        self.bar = tqdm(total=self.total, initial=self.num_timesteps, desc="train-nbv")

    def _on_step(self) -> bool:
        self.bar.update(self.num_timesteps - self.bar.n)
        if self.num_timesteps - self.last_eval >= self.cfg.eval_every:
            self.evaluate()
        if self.num_timesteps - self.last_ckpt >= self.cfg.checkpoint_every:
            self.checkpoint()
        return True

    def _on_training_end(self) -> None:
        if self.num_timesteps > self.last_eval:
            self.evaluate()
        self.checkpoint()
        self.bar.close()

    def evaluate(self) -> None:
        self.last_eval = self.num_timesteps
        r = evaluate_policy_miou(self.model, self.eval_env, self.eval_seeds)
        score = r["occ_miou"] + r["sem_miou"]
        entry = {"steps": self.num_timesteps, **r, "score": score}
        entry["wall_s"] = round(time.time() - self.t0, 1)
        for k in ("occ_miou", "sem_miou", "return"):
            self.logger.record(f"eval/{k}", r[k])
        if score > self.best:
            self.best = score
            save_policy(self.model, self.cfg.out / "best_model.zip")
            entry["best"] = True
        self.curve.append(entry)
        write_json_atomic(self.curve_path, self.curve)
        self.bar.write(json.dumps(entry))

    def checkpoint(self) -> None:
        self.last_ckpt = self.num_timesteps
        self.ckpt.mkdir(parents=True, exist_ok=True)
        save_policy(self.model, self.ckpt / "model.zip")
        save_replay_buffer(self.model.replay_buffer, self.cfg.out / REPLAY_BUFFER)
        state = {"num_timesteps": self.num_timesteps, "fingerprint": self.fingerprint}
        write_json_atomic(self.ckpt / "state.json", state)


def _fingerprint(hp: Hyperparams) -> str:
    fields = dataclasses.asdict(hp) | {"n_timesteps": None}
    if hp.camera_check == "path":  # the exact check: the settings of runs from before the option
        del fields["camera_check"]
    text = json.dumps(fields, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def _checkpoint(cfg: TrainNBVConfig, fingerprint: str) -> PolicyFile | None:
    """The checkpointed agent in OUT, if there is one of the same settings (read before any
    env starts; its replay buffer is read into the rebuilt agent by `_restore`)."""
    state_path = cfg.out / "checkpoint" / "state.json"
    if not state_path.is_file():
        return None
    state = json.loads(state_path.read_text())
    if state.get("fingerprint") != fingerprint:
        raise ValueError(
            f"{cfg.out}: holds a checkpoint made with other settings ({state.get('fingerprint')} "
            f"!= {fingerprint}); use another --out"
        )
    if not (cfg.out / REPLAY_BUFFER).is_file():
        raise FileNotFoundError(
            f"{cfg.out}: its checkpoint has no {REPLAY_BUFFER} to resume from; use another --out"
        )
    return read_policy(cfg.out / "checkpoint" / "model.zip", cfg.device)


def _restore(model: SAC, saved: PolicyFile, cfg: TrainNBVConfig) -> None:
    """Give the agent rebuilt from the run's settings the checkpoint's networks, optimizer
    states, counters and replay buffer."""
    check_observation_space(saved.header.observation_space(), model.observation_space, saved.path)
    saved.apply(model)
    model.num_timesteps = saved.header.num_timesteps
    model._n_updates, model._episode_num = saved.header.n_updates, saved.header.episode_num
    load_replay_buffer(model.replay_buffer, cfg.out / REPLAY_BUFFER)


def check_warm_start(run: Path, hp: Hyperparams) -> None:
    """Refuse, before any env starts, a warm-start run made with another budget or reward."""
    theirs = json.loads((run / "config.json").read_text())["hyperparams"]
    for key in ("budget", "reward"):
        if theirs[key] != getattr(hp, key):
            raise ValueError(
                f"warm_start={run}: its {key} is {theirs[key]!r}, this run's {getattr(hp, key)!r}"
            )


def warm_start(model: SAC, run: Path) -> int:
    """Fill a fresh model's replay buffer with another run's transitions of the same env;
    returns how many there are. A buffer of another observation layout or size raises."""
    try:
        return load_replay_buffer(model.replay_buffer, Path(run) / REPLAY_BUFFER)
    except ValueError as e:
        raise ValueError(f"warm_start={run}: {e}") from e


def init_from(model: SAC, saved: PolicyFile) -> None:
    """Give a fresh model the networks, optimizer states and entropy coefficient of a saved
    one; a policy of another observation layout or architecture raises ValueError."""
    check_observation_space(saved.header.observation_space(), model.observation_space, saved.path)
    if saved.header.tuned_entropy != (model.ent_coef_optimizer is not None):
        raise ValueError(
            f"init={saved.path}: entropy coefficient fixed in one run, tuned in the other"
        )
    try:
        saved.apply(model)
    except ValueError as e:
        raise ValueError(f"init={e}") from e


def train(cfg: TrainNBVConfig) -> dict:
    """Train (or resume) SAC; returns the evaluation curve and where things went. OUT is
    locked for the run; the files it starts from are read before any env starts."""
    cfg.validate()
    hp = load_hyperparams(cfg)
    if cfg.warm_start is not None:
        check_warm_start(Path(cfg.warm_start), hp)
    with output_lock(cfg.out):
        fingerprint = _fingerprint(hp)
        resume = _checkpoint(cfg, fingerprint)
        init = read_policy(cfg.init, cfg.device) if resume is None and cfg.init else None
        write_json_atomic(
            cfg.out / "config.json",
            {"hyperparams": dataclasses.asdict(hp), "fingerprint": fingerprint, "cli": str(cfg)},
        )
        return _train(cfg, hp, fingerprint, resume, init)


def _train(
    cfg: TrainNBVConfig,
    hp: Hyperparams,
    fingerprint: str,
    resume: PolicyFile | None,
    init: PolicyFile | None,
) -> dict:
    """The envs, the agent (fresh, from `init`, or restored from `resume`) and `learn`."""
    torch.set_num_threads(cfg.threads)
    splits = ShelfTaskConfig.default().splits
    train_seeds, val_seeds = splits.range("train"), list(splits.range("val"))[: cfg.eval_scenes]
    venv = SubprocVecEnv(
        [_worker(hp, train_seeds, cfg.seed * 1000 + i, cfg.threads) for i in range(cfg.num_envs)],
        start_method="forkserver",
    )
    eval_env = make_nbv_env(hp.budget, hp.reward)
    try:
        model = NBVSAC(
            hp.policy,
            venv,
            policy_kwargs=dict(hp.policy_kwargs, features_extractor_class=NBVExtractor),
            tensorboard_log=str(cfg.out / "tb"),
            seed=cfg.seed,
            device=cfg.device,
            verbose=0,
            **hp.sac,
        )
        if resume is not None:
            _restore(model, resume, cfg)
        elif init is not None:
            init_from(model, init)
            print(f"init: networks and entropy coefficient of {cfg.init}", flush=True)
        if resume is None and cfg.warm_start is not None:
            n = warm_start(model, Path(cfg.warm_start))
            print(f"warm start: {n} transitions from {cfg.warm_start}", flush=True)
        size = replay_buffer_bytes(venv.observation_space, model.buffer_size)
        print(
            f"replay buffer: {model.buffer_size} transitions x {size / model.buffer_size / 1e3:.1f}"
            f" kB = {size / 1e9:.2f} GB; resuming at step {model.num_timesteps}",
            flush=True,
        )
        cb = _Progress(cfg, hp.n_timesteps, eval_env, val_seeds, fingerprint)
        remaining = hp.n_timesteps - model.num_timesteps
        if remaining > 0:
            model.learn(remaining, callback=cb, reset_num_timesteps=False, tb_log_name="sac")
        return {"out": str(cfg.out), "steps": model.num_timesteps, "eval": cb.curve}
    finally:
        venv.close()
        eval_env.close()
