"""Demonstrations from the scripted expert, stored in HDF5 for behaviour cloning and DAPG.

:func:`record_demos` runs :class:`~graff.baselines.expert.ScriptedExpert` on each object at
random yaws and keeps the successful episodes only (object held off the table for the last
50 steps, :func:`graff.sim.task.episode_success`), until it has ``per_object`` of
them per object or has made ``max_attempts`` attempts. :func:`load_demos` reads a file back.

File layout (format ``graff-demos``, version :data:`FORMAT_VERSION`)::

    /                      attrs: format, format_version, graff_version, created,
                                  expert (JSON: attempts, successes, success_rate per object)
    /episodes/<000000>/    one group per episode, attrs: object, yaw (deg), seed,
                           env_options (JSON: the gym.make options), graff_version
        obs/<key>          (T + 1, ...) every observation stream, row t is the observation
                           before action t; the last row is the final observation
        actions            (T, 30) float32 actions in [-1, 1]: the expert's (the labels)
        executed_actions   (T, 30) float32, only in noisy recordings: what the env received
        rewards            (T,) float64
        held               (T,) bool, the per-step info["held"] (files written before
                           this name: "success")

``env.reset(seed=seed, options={"yaw": yaw})`` on ``gym.make("graff/Grasp-v0",
**env_options)`` followed by the executed actions (``executed_actions`` where present,
else ``actions``) replays an episode exactly.

**Noisy recording** (``action_noise > 0``, DART: Laskey et al., CoRL 2017): the env executes
the expert's action plus Gaussian noise, while the expert's own action is stored as the
label. The demos then visit states a little off the expert's path, labelled with how the
expert corrects from them, so a cloned policy (and DAPG's exploration around it) does not
fall off the demonstrated path at the first perturbation.
"""

from __future__ import annotations

import json
import logging
import time
import zlib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import h5py
import numpy as np
from gymnasium import spaces

import graff
from graff.baselines.expert import ScriptedExpert
from graff.io import atomic_write
from graff.sim.config import STATE_OBS
from graff.sim.task import HOLD_STEPS, episode_success

if TYPE_CHECKING:
    from graff.sim.grasp_env import GraspEnv

logger = logging.getLogger(__name__)

FORMAT = "graff-demos"
FORMAT_VERSION = 1
ATTEMPTS_PER_DEMO = 4
"""Default cap on attempts per object: this many per demonstration wanted."""


class DemoMismatchError(ValueError):
    """A demonstration file does not fit the environment a run uses."""


@dataclass
class DemoEpisode:
    """One demonstration: ``T`` actions and the ``T + 1`` observations around them."""

    object: str
    yaw: float
    seed: int
    env_options: dict[str, Any]
    observations: dict[str, np.ndarray]
    """Per stream, (T + 1, ...): row t is the observation the action at t answered."""
    actions: np.ndarray
    """(T, A) the expert's actions: the labels for behaviour cloning."""
    rewards: np.ndarray
    held: np.ndarray
    executed_actions: np.ndarray | None = None
    """(T, A) the actions the env executed, when they differ from ``actions`` (noisy
    recording); None otherwise."""

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def replay_actions(self) -> np.ndarray:
        """The actions that replay this episode exactly."""
        return self.actions if self.executed_actions is None else self.executed_actions


@dataclass
class Demos:
    """The episodes of a demonstration file, with the file's top-level attributes."""

    path: Path
    episodes: list[DemoEpisode]
    attrs: dict[str, Any]

    @property
    def observation_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shape of one observation per stream (channels last, as the env gives them)."""
        first = self.episodes[0].observations
        return {key: tuple(value.shape[1:]) for key, value in first.items()}

    @property
    def action_size(self) -> int:
        return int(self.episodes[0].actions.shape[1])

    @property
    def objects(self) -> list[str]:
        """Objects with at least one episode, in file order."""
        return list(dict.fromkeys(e.object for e in self.episodes))

    def for_objects(self, objects: Sequence[str]) -> Demos:
        """The episodes of ``objects`` only; :class:`DemoMismatchError` if one has none."""
        missing = sorted(set(objects) - set(self.objects))
        if missing:
            raise DemoMismatchError(
                f"{self.path}: mismatched demonstration file: no demonstrations of "
                f"{missing}; the file has {self.objects}"
            )
        episodes = [e for e in self.episodes if e.object in objects]
        return Demos(self.path, episodes, self.attrs)

    def flatten(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """All (observation, action) pairs for behaviour cloning: ``(obs[key] (N, ...), (N, A))``.

        Each episode contributes its first T observations (the final one has no action).
        """
        obs = {
            key: np.concatenate([e.observations[key][:-1] for e in self.episodes])
            for key in self.observation_shapes
        }
        return obs, np.concatenate([e.actions for e in self.episodes])

    def check_compatible(
        self, observation_space: spaces.Dict, action_space: spaces.Box, prior: str
    ) -> None:
        """Raise :class:`DemoMismatchError` unless the demos fit an env's spaces and prior."""
        env_shapes = {
            key: tuple(cast(spaces.Box, space).shape)
            for key, space in observation_space.spaces.items()
        }
        problems = []
        priors = sorted({str(e.env_options.get("prior")) for e in self.episodes})
        if priors != [prior]:
            problems.append(f"recorded with prior {priors}, the env has prior {prior!r}")
        mine, theirs = set(self.observation_shapes), set(env_shapes)
        if mine - theirs:
            problems.append(f"streams {sorted(mine - theirs)} are not in the env")
        if theirs - mine:
            problems.append(f"the env's streams {sorted(theirs - mine)} are not in the demos")
        for key in sorted(mine & theirs):
            if self.observation_shapes[key] != env_shapes[key]:
                problems.append(
                    f"stream {key!r} has shape {self.observation_shapes[key]} in the demos "
                    f"but {env_shapes[key]} in the env"
                )
        if (self.action_size,) != tuple(action_space.shape):
            problems.append(
                f"actions have size {self.action_size} in the demos "
                f"but shape {tuple(action_space.shape)} in the env"
            )
        if problems:
            raise DemoMismatchError(
                f"{self.path}: mismatched demonstration file: {'; '.join(problems)}"
            )


@dataclass(frozen=True)
class ObjectRecord:
    """How the expert did on one object while recording."""

    attempts: int
    successes: int

    @property
    def success_rate(self) -> float:
        return self.successes / self.attempts if self.attempts else 0.0

    def as_dict(self) -> dict[str, float]:
        return {
            "attempts": self.attempts,
            "successes": self.successes,
            "success_rate": self.success_rate,
        }


def write_demos(
    path: str | Path, episodes: Iterable[DemoEpisode], attrs: Mapping[str, Any] | None = None
) -> int:
    """Write ``episodes`` to an HDF5 file atomically; returns how many were written.

    ``episodes`` may be a generator (each episode is written as it comes). The top-level
    ``attrs`` (dicts stored as JSON) are read after the last episode, so the generator may
    fill them in. Writing no episode at all is an error (and leaves no file).
    """
    count = 0

    def write(tmp: Path) -> None:
        nonlocal count
        with h5py.File(tmp, "w") as f:
            group = f.create_group("episodes")
            for episode in episodes:
                _write_episode(group.create_group(f"{count:06d}"), episode)
                count += 1
            if count == 0:
                raise ValueError(f"{path}: no episodes to write; nothing was saved")
            f.attrs.update(
                format=FORMAT,
                format_version=FORMAT_VERSION,
                graff_version=graff.__version__,
                created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            )
            for name, value in (attrs or {}).items():
                f.attrs[name] = json.dumps(value) if isinstance(value, dict) else value

    atomic_write(path, write)
    return count


def _write_episode(group: h5py.Group, episode: DemoEpisode) -> None:
    group.attrs.update(
        object=episode.object,
        yaw=episode.yaw,
        seed=episode.seed,
        env_options=json.dumps(episode.env_options),
        graff_version=graff.__version__,
    )
    for key, value in episode.observations.items():
        group.create_dataset(f"obs/{key}", data=value, compression="gzip")
    for name in ("actions", "rewards", "held", "executed_actions"):
        if getattr(episode, name) is not None:
            group.create_dataset(name, data=getattr(episode, name), compression="gzip")


def load_demos(path: str | Path) -> Demos:
    """Read a demonstration file written by :func:`write_demos` (or :func:`record_demos`).

    Raises FileNotFoundError for a missing file and ValueError for a file that is empty, is
    not a graff demonstration file, has another format version, holds no episodes, or whose
    episodes disagree on the observation shapes, the action size or their own lengths.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: demonstration file not found")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: empty demonstration file (0 bytes)")
    try:
        handle = h5py.File(path, "r")
    except OSError as err:
        raise ValueError(f"{path}: not an HDF5 demonstration file ({err})") from err
    with handle:
        attrs = {k: v.item() if isinstance(v, np.generic) else v for k, v in handle.attrs.items()}
        if attrs.get("format") != FORMAT:
            raise ValueError(f"{path}: not a {FORMAT} file (format {attrs.get('format')!r})")
        if int(attrs["format_version"]) != FORMAT_VERSION:
            raise ValueError(
                f"{path}: format version {attrs['format_version']}, "
                f"this graff reads version {FORMAT_VERSION}"
            )
        groups = handle.get("episodes", {})
        try:
            episodes = [_read_episode(group) for _, group in sorted(groups.items())]
        except KeyError as err:
            raise ValueError(f"{path}: corrupt demonstration file ({err})") from err
    if not episodes:
        raise ValueError(f"{path}: empty demonstration file (no episodes)")
    if "expert" in attrs:
        attrs["expert"] = json.loads(attrs["expert"])
    demos = Demos(path, episodes, attrs)
    for index, episode in enumerate(episodes):
        shapes = {key: value.shape[1:] for key, value in episode.observations.items()}
        if shapes != demos.observation_shapes or episode.actions.shape[1:] != (demos.action_size,):
            raise ValueError(f"{path}: episode {index} has other observation or action shapes")
        steps = len(episode)
        lengths = {len(v) for v in episode.observations.values()}
        executed = episode.replay_actions.shape
        if (
            lengths != {steps + 1}
            or len(episode.rewards) != steps
            or len(episode.held) != steps
            or executed != episode.actions.shape
        ):
            raise ValueError(
                f"{path}: episode {index} is corrupt: {steps} actions need {steps + 1} "
                f"observations and {steps} rewards, held flags and executed actions"
            )
    return demos


def _read_episode(group: h5py.Group) -> DemoEpisode:
    attrs = group.attrs
    return DemoEpisode(
        object=str(attrs["object"]),
        yaw=float(attrs["yaw"]),
        seed=int(attrs["seed"]),
        env_options=json.loads(attrs["env_options"]),
        observations={key: value[()] for key, value in group["obs"].items()},
        actions=group["actions"][()],
        rewards=group["rewards"][()],
        held=group["held" if "held" in group else "success"][()],
        executed_actions=group["executed_actions"][()] if "executed_actions" in group else None,
    )


# ------------------------------------------------------------------- recording
def record_demos(
    objects: Sequence[str],
    out: str | Path,
    per_object: int = 25,
    seed: int = 0,
    obs: Sequence[str] = STATE_OBS,
    prior: str = "graff",
    env: Mapping[str, Any] | None = None,
    max_attempts: int | None = None,
    action_noise: float = 0.0,
) -> dict[str, ObjectRecord]:
    """Record ``per_object`` successful expert episodes per object into the HDF5 file ``out``.

    Each attempt resets with a seed and a yaw uniform over the object's own start-yaw range
    (the task's, :attr:`graff.sim.grasp_env.GraspEnv.yaw_range`, where evaluation starts),
    both drawn from a generator seeded by ``seed`` and the object's name. An object stops after
    ``max_attempts`` attempts (default ``4 * per_object``), with a warning if it is short.

    Args:
        objects: object names (anything ``graff/Grasp-v0``'s ``object`` option takes).
        out: the file to write (atomically; an existing file is replaced).
        per_object: successful episodes wanted per object.
        seed: the recording's seed.
        obs: observation streams to record.
        prior: the env's prior (sets the ``distances`` stream and the reward).
        env: further ``gym.make`` options, e.g. ``{"noise": "paper"}``.
        max_attempts: attempts per object at most (default: 4 x ``per_object``).
        action_noise: std of the Gaussian noise added to the executed actions (noisy
            recording, see the module docstring); 0 records the expert as it acts.

    Returns:
        Per object, the attempts made and successes kept (also stored in the file's
        ``expert`` attribute).
    """
    if per_object < 1:
        raise ValueError(f"per_object must be >= 1, got {per_object}")
    if not 0 <= action_noise <= 1:
        raise ValueError(f"action_noise must be in [0, 1], got {action_noise}")
    max_attempts = max_attempts or ATTEMPTS_PER_DEMO * per_object
    records: dict[str, dict[str, float]] = {}

    def successes() -> Iterator[DemoEpisode]:
        for name in objects:
            options = {**(env or {}), "object": name, "obs": list(obs), "prior": prior}
            environment = gym.make(graff.ENV_ID, **options)
            expert = ScriptedExpert(environment)
            yaw_range = cast("GraspEnv", environment.unwrapped).yaw_range
            rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
            kept = attempts = 0
            while kept < per_object and attempts < max_attempts:
                attempts += 1
                episode_seed, yaw = int(rng.integers(2**31)), float(rng.uniform(*yaw_range))
                episode = _demonstrate(
                    environment, expert, episode_seed, yaw, options, action_noise
                )
                if episode_success(episode.held, HOLD_STEPS):
                    kept += 1
                    yield episode
            environment.close()
            record = ObjectRecord(attempts, kept)
            records[name] = record.as_dict()
            log = logger.warning if kept < per_object else logger.info
            log(
                "%s: %d/%d demonstrations kept from %d attempts (expert success %.0f%%)",
                name,
                kept,
                per_object,
                attempts,
                100 * record.success_rate,
            )

    write_demos(out, successes(), attrs={"expert": records, "action_noise": action_noise})
    return {
        name: ObjectRecord(int(r["attempts"]), int(r["successes"])) for name, r in records.items()
    }


def _demonstrate(
    env: gym.Env,
    expert: ScriptedExpert,
    seed: int,
    yaw: float,
    options: dict[str, Any],
    action_noise: float = 0.0,
) -> DemoEpisode:
    """One expert episode with everything :class:`DemoEpisode` stores."""
    obs, info = env.reset(seed=seed, options={"yaw": yaw})
    expert.reset()
    noise = np.random.default_rng(seed)
    observations, actions, executed, rewards, held = [obs], [], [], [], []
    done = False
    while not done:
        action = executed_action = expert.act(obs)
        if action_noise > 0:
            perturbed = action + noise.normal(0.0, action_noise, action.shape)
            executed_action = np.clip(perturbed, -1.0, 1.0).astype(np.float32)
            executed.append(executed_action)
        obs, reward, terminated, truncated, info = env.step(executed_action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        held.append(info["held"])
        done = terminated or truncated
    return DemoEpisode(
        object=str(info["object"]),
        yaw=yaw,
        seed=seed,
        env_options=options,
        observations={key: np.stack([o[key] for o in observations]) for key in obs},
        actions=np.asarray(actions, dtype=np.float32),
        rewards=np.asarray(rewards, dtype=np.float64),
        held=np.asarray(held, dtype=bool),
        executed_actions=np.asarray(executed, dtype=np.float32) if executed else None,
    )
