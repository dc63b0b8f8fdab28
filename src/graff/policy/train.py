"""Stage II training: PPO on graff/Grasp-v0 with GRAFF's network, resumable.

A run directory holds everything needed to inspect, resume or reuse a run::

    config.json                  TrainConfig, env options, seed, package versions
    checkpoints/step_<N>.zip     model + optimiser state (SB3), every ppo.checkpoint_every steps
    checkpoints/step_<N>.pkl     observation-normaliser statistics and RNG states
    checkpoints/latest.json      which checkpoint is newest
    episodes.csv                 one row per finished episode (success, reward terms, ...)
    training.json                env steps and wall-clock seconds of training, per session
                                 and at each checkpoint
    tb/                          TensorBoard logs
    model.zip, normalizer.pkl    the final policy

``train(config, run)`` starts a run; ``resume(run)`` continues it from its newest checkpoint
after an interruption, with the same step count, optimiser state, normaliser statistics
and random-number generator states.
"""

from __future__ import annotations

import copy
import csv
import logging
import pickle
import random
import shutil
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any, SupportsFloat, cast

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.utils import LinearSchedule, set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize

from graff.io import atomic_write, command_line, read_json, write_json
from graff.io import versions as package_versions
from graff.policy.agent import PolicyMismatchError, TrainedPolicy
from graff.policy.config import (
    FAILURE_WINDOW,
    PPOConfig,
    TrainConfig,
    TrainConfigError,
    env_options,
    object_weights,
)
from graff.policy.curve import episode_rows
from graff.policy.network import policy_kwargs
from graff.policy.vec_env import ThreadedVecEnv, WorkerPoolVecEnv
from graff.sim.rollout import REWARD_FIELDS, EpisodeLog
from graff.sim.start_states import StartStateBank

logger = logging.getLogger(__name__)

EPISODE_FIELDS = (
    "timesteps",
    "env",
    "object",
    "yaw",
    "success",
    "held_steps",
    "return",
    *REWARD_FIELDS,
    "final_affordance_distance",
    "length",
    "unstable",
    "start_step",
)


class EpisodeStats(gym.Wrapper):
    """Adds ``info["episode_stats"]`` (:meth:`graff.sim.rollout.EpisodeLog.stats`: start yaw,
    success, held streak, return, reward-term sums) at the end of each episode."""

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._log = EpisodeLog(yaw=float(info["yaw"]), start_step=int(info["start_step"]))
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._log.add(reward, info)
        if terminated or truncated:
            info["episode_stats"] = self._log.stats()
        return obs, reward, terminated, truncated, info


def make_env_fn(options: dict[str, Any], rank: int, seed: int):
    """A picklable constructor of one monitored training env."""

    def make() -> gym.Env:
        import graff  # noqa: F401  (registers the env in the worker process)

        env = Monitor(EpisodeStats(gym.make("graff/Grasp-v0", **options)))
        env.reset(seed=seed + rank)
        env.action_space.seed(seed + rank)
        return env

    return make


def make_vec_env(config: TrainConfig, n_envs: int | None = None, seed: int | None = None) -> VecEnv:
    """The vectorised training envs, over ``config.ppo.workers`` workers: processes, the
    learner's process and processes, or threads (:attr:`PPOConfig.parallel`)."""
    n_envs = n_envs or config.ppo.n_envs
    workers = min(config.ppo.workers, n_envs)
    seed = config.seed if seed is None else seed
    options = env_options(config)
    fns = [make_env_fn(options, rank, seed) for rank in range(n_envs)]
    parallel = config.ppo.parallel
    if workers == 1:
        return DummyVecEnv(fns)
    if parallel == "threads":
        return ThreadedVecEnv(fns, workers)
    # One env built here first: a bad option or object fails in this process, with its own
    # message, rather than as a traceback from every worker.
    gym.make("graff/Grasp-v0", **options).close()
    inline = parallel == "inline"
    return WorkerPoolVecEnv(
        fns, workers, inline=inline, inline_envs=config.ppo.inline_envs if inline else None
    )


def normalize_observations(venv: VecEnv, config: TrainConfig) -> VecNormalize:
    """SB3's VecNormalize: running mean/std of the non-image streams and, with
    ``normalize_reward``, returns scaled by their running std (discounted with PPO's gamma).
    Only the learner sees scaled rewards; episode statistics and evaluation stay raw."""
    keys = [k for k in config.obs if k != "image"]
    return VecNormalize(
        venv,
        norm_obs=config.ppo.normalize_obs and bool(keys),
        norm_reward=config.ppo.normalize_reward,
        norm_obs_keys=keys or None,
        gamma=config.ppo.gamma,
    )


# ------------------------------------------------------------------- callbacks
class EpisodeLogger(BaseCallback):
    """Logs finished episodes to TensorBoard (success rate, reward terms) and episodes.csv."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path
        self._recent: list[dict[str, Any]] = []

    def _on_training_start(self) -> None:
        # A resumed run redoes the episodes logged after its checkpoint: drop those rows.
        rows = episode_rows(self.path, upto=self.num_timesteps) if self.path.exists() else []

        def write(tmp: Path) -> None:
            with tmp.open("w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=EPISODE_FIELDS)
                writer.writeheader()
                writer.writerows(rows)

        atomic_write(self.path, write)

    def _on_step(self) -> bool:
        rows = []
        for env_index, info in enumerate(self.locals["infos"]):
            stats = info.get("episode_stats")
            if stats is not None:
                rows.append({"timesteps": self.num_timesteps, "env": env_index, **stats})
        if rows:
            with self.path.open("a", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=EPISODE_FIELDS)
                writer.writerows(rows)
            self._recent = (self._recent + rows)[-100:]
        return True

    def _on_rollout_end(self) -> None:
        if not self._recent:
            return
        for key in ("success", "held_steps", *REWARD_FIELDS, "final_affordance_distance"):
            values = [float(r[key]) for r in self._recent]
            self.logger.record(f"episode/{key}", float(np.nanmean(values)))


class TrainingClock:
    """Wall-clock seconds and env steps of a run, over all its sessions (``training.json``)."""

    def __init__(self, run: Path, start_step: int) -> None:
        self.path = run / "training.json"
        previous = read_json(self.path, "training log") if self.path.is_file() else {}
        self.sessions: list[dict[str, Any]] = list(previous.get("sessions", []))
        self.checkpoints: dict[str, float] = {
            step: seconds
            for step, seconds in previous.get("checkpoints", {}).items()
            if int(step) <= start_step  # a resumed run drops the ones it will redo
        }
        self.session = {"command": command_line(), "start_step": start_step}
        self.start = time.perf_counter()

    def write(self, step: int, checkpoint: bool = False) -> None:
        """Record the run's progress at ``step``; ``checkpoint``: a checkpoint was saved there."""
        session = {
            **self.session,
            "end_step": step,
            "seconds": round(time.perf_counter() - self.start, 1),
        }
        sessions = [*self.sessions, session]
        seconds = round(sum(s["seconds"] for s in sessions), 1)
        if checkpoint:
            self.checkpoints[str(step)] = seconds
        write_json(
            self.path,
            {
                "steps": step,
                "seconds": seconds,
                "sessions": sessions,
                "checkpoints": dict(self.checkpoints),
            },
        )


class Checkpointer(BaseCallback):
    """Saves model, optimiser, normaliser and RNG states atomically, at the first rollout
    boundary after every ``every`` steps (after the update, so a resumed run starts where
    this one goes on)."""

    def __init__(self, run: Path, every: int, clock: TrainingClock | None = None) -> None:
        super().__init__()
        self.run = run
        self.every = every
        self.clock = clock
        self._next = 0

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.every + 1) * self.every

    def _on_rollout_start(self) -> None:
        if self.num_timesteps >= self._next:
            save_checkpoint(self.model, self.run)
            if self.clock is not None:
                self.clock.write(self.num_timesteps, checkpoint=True)
            self._next = (self.num_timesteps // self.every + 1) * self.every

    def _on_step(self) -> bool:
        return True


class Curricula(BaseCallback):
    """Sets each env's object-mass scale and start-yaw band from the config's curricula
    (:meth:`TrainConfig.mass_scale_at`, :meth:`TrainConfig.yaw_band_at`) at every rollout
    start; the envs apply them at their next reset."""

    def __init__(self, config: TrainConfig) -> None:
        super().__init__()
        self.config = config

    def _on_rollout_start(self) -> None:
        apply_curricula(self.training_env, self.config, self.num_timesteps)

    def _on_step(self) -> bool:
        return True


def apply_curricula(venv: VecEnv, config: TrainConfig, step: int) -> None:
    """Give every env the curricula's mass scale, yaw band and start-state share at ``step``
    (nothing for a curriculum the config does not have)."""
    if config.mass_curriculum is not None:
        venv.env_method("set_curriculum", mass_scale=config.mass_scale_at(step))
    if config.yaw_curriculum is not None:
        venv.env_method("set_curriculum", yaw_band=config.yaw_band_at(step))
    if config.start_states is not None:
        venv.env_method("set_curriculum", start_share=config.start_share_at(step))


class ObjectSampler(BaseCallback):
    """``object_sampling="by_failure"``: at every rollout start, gives the envs each
    object's probability (:func:`graff.policy.config.object_weights`) from the outcomes of
    the run's training episodes so far (on resume, those in its ``episodes.csv``)."""

    def __init__(self, episodes: Path) -> None:
        super().__init__()
        self.episodes = episodes
        self.outcomes: dict[str, deque[bool]] = {}

    def _on_training_start(self) -> None:
        self.outcomes = episode_outcomes(self.episodes, self.num_timesteps)

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            stats = info.get("episode_stats")
            if stats is not None:
                record_outcome(self.outcomes, stats["object"], bool(stats["success"]))
        return True

    def _on_rollout_start(self) -> None:
        weights = set_object_weights(self.training_env, self.outcomes)
        for name, weight in weights.items():  # TensorBoard: objects/weight_NAME
            self.logger.record(f"objects/weight_{name}", weight)


def episode_outcomes(episodes: Path, upto: int) -> dict[str, deque[bool]]:
    """Each object's last :data:`FAILURE_WINDOW` training outcomes up to env step ``upto``."""
    outcomes: dict[str, deque[bool]] = {}
    for row in episode_rows(episodes, upto=upto) if episodes.is_file() else []:
        record_outcome(outcomes, row["object"], row["success"] == "True")
    return outcomes


def record_outcome(outcomes: dict[str, deque[bool]], name: str, success: bool) -> None:
    """Append one training episode's outcome to its object's window."""
    outcomes.setdefault(name, deque(maxlen=FAILURE_WINDOW)).append(success)


def set_object_weights(venv: VecEnv, outcomes: Mapping[str, Sequence[bool]]) -> dict[str, float]:
    """Give every env (all draw from the run's objects) the ``by_failure`` probabilities;
    returns them."""
    weights = object_weights(outcomes, venv.get_attr("object_names", indices=[0])[0])
    venv.env_method("set_curriculum", object_weights=weights)
    return weights


START_STATES_FILE = "start_states.npz"
"""A run's copy of its start-state bank (what a resume reads)."""


def load_start_states(venv: VecEnv, config: TrainConfig, run: Path) -> None:
    """Give every env the config's start-state bank (a path relative to ``run`` or absolute);
    each env checks it fits its objects and task (one-line errors)."""
    if config.start_states is not None:
        venv.env_method("set_curriculum", start_states=str(run / config.start_states))


@dataclass
class _Rates:
    start: float = field(default_factory=time.perf_counter)
    steps: int = 0


class UpdateThreads(BaseCallback):
    """Gives the PPO update ``update`` torch threads (the envs wait meanwhile) and the
    rollout's policy steps ``rollout`` threads. SB3 calls ``on_rollout_end`` just before
    the update and ``on_rollout_start`` after it."""

    def __init__(self, rollout: int, update: int) -> None:
        super().__init__()
        self.rollout, self.update = rollout, update

    def _on_rollout_start(self) -> None:
        torch.set_num_threads(self.rollout)

    def _on_rollout_end(self) -> None:
        torch.set_num_threads(self.update)

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        torch.set_num_threads(self.rollout)


class StepRate(BaseCallback):
    """Logs environment steps per second including learning (``time/steps_per_s``)."""

    def _on_training_start(self) -> None:
        self._rates = _Rates(steps=self.num_timesteps)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        elapsed = time.perf_counter() - self._rates.start
        if elapsed > 0:
            self.logger.record(
                "time/steps_per_s", (self.num_timesteps - self._rates.steps) / elapsed
            )


# ----------------------------------------------------------------- checkpoints
def _rng_state() -> dict[str, Any]:
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }


def _set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def save_checkpoint(model: BaseAlgorithm, run: Path) -> Path:
    """Write ``checkpoints/step_<N>.{zip,pkl}`` and point ``latest.json`` at them."""
    folder = run / "checkpoints"
    stem = f"step_{model.num_timesteps:012d}"
    _save_model(model, folder / f"{stem}.zip")
    venv = model.get_env()
    assert venv is not None, "a training model has its envs"
    extra = {
        "normalizer": model.get_vec_normalize_env(),
        "rng": _rng_state(),
        "envs": venv.env_method("resume_state"),
        "num_timesteps": model.num_timesteps,
    }
    atomic_write(folder / f"{stem}.pkl", lambda tmp: tmp.write_bytes(_dump_extra(extra)))
    write_json(folder / "latest.json", {"step": model.num_timesteps, "stem": stem})
    return folder / f"{stem}.zip"


def _save_model(model: BaseAlgorithm, path: Path) -> None:
    def write(tmp: Path) -> None:
        with tmp.open("wb") as f:
            model.save(f)

    atomic_write(path, write)


def _dump_extra(extra: dict[str, Any]) -> bytes:
    normalizer = extra["normalizer"]
    state = {
        "obs_rms": normalizer.obs_rms if normalizer is not None else None,
        "ret_rms": normalizer.ret_rms if normalizer is not None else None,
        "returns": normalizer.returns.copy() if normalizer is not None else None,
        "rng": extra["rng"],
        "envs": extra["envs"],
        "num_timesteps": extra["num_timesteps"],
    }
    return pickle.dumps(state)


def latest_checkpoint(run: Path) -> tuple[Path, Path] | None:
    """Paths of the newest checkpoint's model and state, or None if there is none."""
    pointer = run / "checkpoints" / "latest.json"
    if not pointer.is_file():
        return None
    stem = read_json(pointer, "checkpoint pointer")["stem"]
    model, state = run / "checkpoints" / f"{stem}.zip", run / "checkpoints" / f"{stem}.pkl"
    if not (model.is_file() and state.is_file()):
        raise FileNotFoundError(f"{pointer}: points at missing checkpoint files {stem}.*")
    return model, state


RESUME_FILES = ("config.json", "training.json", "episodes.csv", "start_states.npz")
"""A run's files that a resume reads (besides its newest checkpoint), copied when present."""


def pack_for_resume(run: str | Path, out: str | Path) -> Path:
    """Copy what ``resume`` needs from ``run`` to ``out`` (its config, clock, episode log,
    start-state bank, ``evaluations/`` and newest checkpoint, not TensorBoard logs or older
    checkpoints), so a long run can be committed and continued on another machine with
    ``graff train --resume OUT``. Older checkpoints of an earlier pack in ``out`` are removed."""
    run, out = Path(run), Path(out)
    if out.resolve() == run.resolve():
        raise ValueError(f"{out}: pack to a folder other than the run's")
    read_json(run / "config.json", "run config (is this a graff run directory?)")
    found = latest_checkpoint(run)
    if found is None:
        raise FileNotFoundError(f"{run}: no checkpoint yet; nothing a resume could start from")
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    for source in found:
        atomic_write(out / "checkpoints" / source.name, partial(shutil.copyfile, source))
    for name in RESUME_FILES:
        if (run / name).is_file():
            atomic_write(out / name, partial(shutil.copyfile, run / name))
    if (run / "evaluations").is_dir():
        shutil.copytree(run / "evaluations", out / "evaluations", dirs_exist_ok=True)
    pointer = run / "checkpoints" / "latest.json"
    write_json(out / "checkpoints" / "latest.json", read_json(pointer, "checkpoint pointer"))
    keep = {source.name for source in found}
    for stale in (out / "checkpoints").glob("step_*"):
        if stale.name not in keep:
            stale.unlink()
    return out


# ----------------------------------------------------------------------- train
def learning_rate(ppo: PPOConfig) -> float | LinearSchedule:
    """SB3's learning rate for a config: a number, or a schedule of the progress left."""
    if ppo.lr_schedule == "linear":
        return LinearSchedule(ppo.learning_rate, 0.0, 1.0)
    return ppo.learning_rate


def ppo_kwargs(config: TrainConfig, run: Path | None) -> dict[str, Any]:
    """Stable-Baselines3 ``PPO`` arguments for a config (TensorBoard logs under ``run/tb``)."""
    ppo = config.ppo
    return {
        "learning_rate": learning_rate(ppo),
        "n_steps": ppo.n_steps,
        "batch_size": ppo.batch_size,
        "n_epochs": ppo.n_epochs,
        "gamma": ppo.gamma,
        "gae_lambda": ppo.gae_lambda,
        "clip_range": ppo.clip_range,
        "ent_coef": ppo.ent_coef,
        "vf_coef": ppo.vf_coef,
        "max_grad_norm": ppo.max_grad_norm,
        "use_sde": ppo.use_sde,
        "sde_sample_freq": ppo.sde_sample_freq,
        "policy_kwargs": {
            **policy_kwargs(ppo.network, ppo.net_width),
            "log_std_init": ppo.log_std_init,
        },
        "tensorboard_log": None if run is None else str(run / "tb"),
        "seed": config.seed,
        "device": ppo.device,
        "verbose": 0,
    }


def train(
    config: TrainConfig, run: str | Path, progress: bool = True, init: str | Path | None = None
) -> Path:
    """Train a new run in ``run`` (which must not hold a run already); returns the model path.

    With ``init`` (a run directory, policy folder or checkpoint ``.zip``) the run starts from
    that policy's weights (actor, critic and action std) and observation-normaliser
    statistics instead of a fresh network; the optimiser, return normaliser and step count
    start afresh. Its observations and network must match ``config``'s."""
    run = Path(run)
    if config.ppo.total_steps < 1:
        raise TrainConfigError(
            f"total_steps must be at least 1 to train, got {config.ppo.total_steps}"
        )
    if (run / "config.json").exists():
        raise FileExistsError(f"{run}: already holds a run; use resume (graff train --resume)")
    start = None if init is None else TrainedPolicy(init)
    bank = None if config.start_states is None else StartStateBank.load(config.start_states)
    set_random_seed(config.seed)
    # Before any torch op: the initial weights' orthogonal init differs in its last bits
    # with the number of threads, so a same-seed run is only identical with the same count.
    torch.set_num_threads(config.ppo.torch_threads)
    # The envs come first, so a bad option or object leaves no half-made run folder behind.
    venv = normalize_observations(make_vec_env(config), config)
    try:
        if start is not None:
            _check_init(start, venv, config)
        load_start_states(venv, config, Path.cwd())
        apply_curricula(venv, config, 0)
        run.mkdir(parents=True, exist_ok=True)
        if bank is not None:  # the run keeps its own copy: a resume needs nothing else
            bank.save(run / START_STATES_FILE)
            config = replace(config, start_states=START_STATES_FILE)
        write_json(
            run / "config.json",
            {
                "train": config.to_dict(),
                "env_options": env_options(config),
                "seed": config.seed,
                "command": command_line(),
                "versions": package_versions(),
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                **({} if init is None else {"init": str(init)}),
            },
        )
        model = PPO("MultiInputPolicy", venv, **ppo_kwargs(config, run))
        if start is not None:
            _start_from(model, venv, start)
    except BaseException:
        venv.close()
        raise
    return learn(model, config, run, progress, reset=True)


def _check_init(start: TrainedPolicy, venv: VecNormalize, config: TrainConfig) -> None:
    """Raise ``PolicyMismatchError`` unless ``start`` fits the run's observations and network."""
    start.check_compatible(cast(gym.spaces.Dict, venv.observation_space))
    saved = start.config.get("train", {}).get("ppo", {})
    mine = config.ppo
    for name in ("network", "net_width"):
        if name in saved and saved[name] != getattr(mine, name):
            raise PolicyMismatchError(
                f"--init policy {start.run} has {name}={saved[name]!r}, this run "
                f"{getattr(mine, name)!r}"
            )


def _start_from(model: PPO, venv: VecNormalize, start: TrainedPolicy) -> None:
    """Copy ``start``'s weights into ``model`` and its observation statistics into ``venv``."""
    model.policy.load_state_dict(start.policy.state_dict())
    if start.obs_rms is not None and venv.norm_obs:
        venv.obs_rms = copy.deepcopy(start.obs_rms)


def resume(run: str | Path, progress: bool = True, total_steps: int | None = None) -> Path:
    """Continue an interrupted run from its newest checkpoint (or finish if already done)."""
    run = Path(run)
    meta = read_json(run / "config.json", "run config (is this a graff run directory?)")
    if meta.get("method") in ("dapg", "bc"):
        raise ValueError(
            f"{run}: a {meta['method']} run; resuming it as PPO would drop the demonstration "
            "term (start it again with graff dapg train)"
        )
    config = TrainConfig.from_dict(meta["train"])
    if total_steps is not None:
        config = config.with_ppo(total_steps=total_steps)
    found = latest_checkpoint(run)
    if found is None:
        raise FileNotFoundError(f"{run}: no checkpoint to resume from; start again with train")
    model_path, state_path = found
    state = pickle.loads(state_path.read_bytes())
    torch.set_num_threads(config.ppo.torch_threads)
    venv = normalize_observations(make_vec_env(config), config)
    if state["obs_rms"] is not None:
        venv.obs_rms = state["obs_rms"]
        venv.ret_rms = state["ret_rms"]
    if state.get("returns") is not None:
        venv.returns = state["returns"]
    model = PPO.load(
        model_path, env=venv, device=config.ppo.device, tensorboard_log=str(run / "tb")
    )
    # The resets at the end of the last rollout used the scale set at that rollout's start.
    rollout = config.ppo.n_envs * config.ppo.n_steps
    load_start_states(venv, config, run)
    apply_curricula(venv, config, model.num_timesteps - rollout)
    if config.object_sampling == "by_failure":  # as at the last rollout's start
        outcomes = episode_outcomes(run / "episodes.csv", model.num_timesteps - rollout)
        set_object_weights(venv, outcomes)
    _restore_envs(model, venv, state.get("envs"))
    _set_rng_state(state["rng"])
    logger.info("resuming %s at step %d", run, model.num_timesteps)
    return learn(model, config, run, progress, reset=False)


def _restore_envs(model: PPO, venv: VecNormalize, envs: list[dict] | None) -> None:
    """Give each env its checkpointed random state. When every env was at the start of an
    episode (the rollout ended where the episodes did), replay those resets so the run
    continues exactly as it would have: same observations, normaliser and episode starts.
    Otherwise the interrupted episodes start again from the restored random states."""
    inner = venv.venv
    inner._reset_seeds()  # PPO.load re-seeded the envs; the checkpointed states replace that
    if not envs or len(envs) != inner.num_envs:
        return
    for index, env in enumerate(envs):
        inner.env_method("restore_rng", env["rng"], indices=[index])
    if all(env["at_episode_start"] for env in envs):
        raw = cast(dict[str, np.ndarray], inner.reset())  # the resets the run made, once
        venv.old_obs = raw
        model._last_obs = venv.normalize_obs(raw)
        model._last_episode_starts = np.ones(inner.num_envs, dtype=bool)


def learn(model: PPO, config: TrainConfig, run: Path, progress: bool, reset: bool) -> Path:
    """Run ``model.learn`` to ``config``'s total steps with graff's callbacks; save the policy."""
    remaining = config.ppo.total_steps - model.num_timesteps
    torch.set_num_threads(config.ppo.torch_threads)
    clock = TrainingClock(run, model.num_timesteps)
    callbacks = CallbackList(
        [
            EpisodeLogger(run / "episodes.csv"),  # first: a resume truncates the log
            Checkpointer(run, config.ppo.checkpoint_every, clock),
            Curricula(config),
            *([ObjectSampler(run / "episodes.csv")] if config.object_sampling != "uniform" else []),
            StepRate(),
            UpdateThreads(config.ppo.torch_threads, config.ppo.learner_update_threads),
        ]
    )
    try:
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=callbacks,
                tb_log_name="ppo",
                reset_num_timesteps=reset,
                progress_bar=progress,
            )
        save_checkpoint(model, run)
        save_policy(model, run)
        clock.write(model.num_timesteps, checkpoint=True)
    finally:
        train_env = model.get_env()
        assert train_env is not None  # PPO was built with its env
        train_env.close()
    return run / "model.zip"


def save_policy(model: PPO, run: Path) -> None:
    """The final policy: ``model.zip`` and ``normalizer.pkl`` beside ``config.json``."""
    _save_model(model, run / "model.zip")
    normalizer = model.get_vec_normalize_env()
    payload = pickle.dumps({"obs_rms": normalizer.obs_rms if normalizer else None})
    atomic_write(run / "normalizer.pkl", lambda tmp: tmp.write_bytes(payload))
