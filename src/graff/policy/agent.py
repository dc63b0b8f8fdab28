"""Load a trained policy and act with it, e.g. for evaluation in a fresh process.

Policy folders (:mod:`graff.policy.folder`) are loaded without unpickling anything; a
training run's own ``model.zip`` and checkpoints go through SB3's ``PPO.load``
(:class:`TrainedPolicy` says which is which).
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.running_mean_std import RunningMeanStd

from graff.io import read_json
from graff.policy.folder import (
    CLIP_OBS,
    EPSILON,
    LEGACY_FILES,
    NORMALIZER,
    POLICY_JSON,
    SHIPPED_OBJECTS,
    WEIGHTS,
    UnsafePolicyError,
    build_policy,
    describe_network,
    is_policy_folder,
    legacy_error,
    read_description,
    read_normalizer,
    read_weights,
)

__all__ = [
    "PolicyMismatchError",
    "TrainedPolicy",
    "UnsafePolicyError",
    "is_training_run",
    "load_pickled_policy",
    "normalize_observation",
]


class PolicyMismatchError(ValueError):
    """A saved policy does not fit the environment it is asked to act in."""


class TrainedPolicy:
    """A saved PPO policy with its observation normaliser; ``act(obs)`` is deterministic.

    ``run`` is one of:

    * a policy folder (``graff export``'s, :mod:`graff.policy.folder`): the network is
      rebuilt from ``network.json`` and given its tensors and arrays; nothing is unpickled,
      so a folder from anyone is safe to load. A policy folder in the old pickled format
      (``model.zip``, ``normalizer.pkl``) is refused with :class:`UnsafePolicyError`;
      ``graff export --convert-legacy FOLDER`` converts one whose source you trust.
    * a training run directory (``graff train``'s or ``graff dapg train``'s: ``config.json``
      and ``checkpoints/``, no ``policy.json``; its final ``model.zip``) or one of its
      ``checkpoints/step_N.zip``. These are loaded with SB3's ``PPO.load``, which unpickles
      and so can run code: they are meant for your own training output (evaluation, curves,
      ``--init``). Share a run with ``graff export``, which writes a policy folder.
    """

    def __init__(self, run: str | Path, device: str = "cpu", deterministic: bool = True) -> None:
        path = Path(run)
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such run directory or policy file")
        # One observation at a time: extra threads only contend with the simulator.
        torch.set_num_threads(1)
        self.deterministic = deterministic
        self.clip_obs, self.epsilon = CLIP_OBS, EPSILON
        self._policy_kwargs: dict[str, Any] | None = None
        self.description: dict[str, Any] | None = None
        """A policy folder's ``network.json`` (None for a training run)."""
        self.obs_rms: dict[str, RunningMeanStd] | None = None
        self.steps: int | None = None
        """Env steps the policy was trained for (None when the folder does not say)."""
        if path.is_dir() and is_policy_folder(path):
            self.run = path
            self._load_folder(path, device)
        else:
            self.run, model_path, stats_path = _training_files(path)
            loaded = load_pickled_policy(model_path, stats_path, device)
            self.policy, self.obs_rms, self._policy_kwargs, self.steps = loaded
        config = self.run / "config.json"
        self.config: dict[str, Any] = read_json(config, "run config") if config.is_file() else {}

    def _load_folder(self, folder: Path, device: str) -> None:
        """Rebuild the network of a policy folder and load its tensors and statistics."""
        self.description = description = read_description(folder)
        try:
            self.policy = build_policy(description, device)
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"{folder}: bad policy network description ({err})") from None
        state = read_weights(folder / WEIGHTS, device)
        try:
            self.policy.load_state_dict(state)
        except RuntimeError as err:
            first = "; ".join(line.strip() for line in str(err).splitlines()[:2])
            message = f"{folder / WEIGHTS}: weights do not fit the network ({first})"
            raise ValueError(message) from None
        normalizer = description.get("normalizer")
        if normalizer is not None:
            try:
                keys = [str(k) for k in normalizer["keys"]]
                self.clip_obs = float(normalizer["clip_obs"])
                self.epsilon = float(normalizer["epsilon"])
            except (KeyError, TypeError, ValueError) as err:
                raise ValueError(f"{folder}: bad normaliser description ({err})") from None
            self.obs_rms = read_normalizer(folder / NORMALIZER, keys)
            _check_statistics(folder, self.obs_rms, self.observation_space)
        shipped = folder / POLICY_JSON
        record = read_json(shipped, "policy record") if shipped.is_file() else {}
        steps = record.get("steps") if isinstance(record, dict) else None
        self.steps = int(steps) if isinstance(steps, int) else None

    @property
    def observation_space(self) -> gym.spaces.Dict:
        """The observations the policy takes (images channels-first, as SB3 hands them)."""
        return cast(gym.spaces.Dict, self.policy.observation_space)

    def network_description(self) -> dict[str, Any]:
        """``network.json``'s network part for this policy (:mod:`graff.policy.folder`)."""
        if self.description is not None:
            return {k: v for k, v in self.description.items() if k != "normalizer"}
        assert self._policy_kwargs is not None  # a training run's, from its model.zip
        return describe_network(self.policy, self._policy_kwargs)

    @property
    def env_options(self) -> dict[str, Any]:
        """The environment options the policy was trained with. A policy folder may carry
        the objects it was trained on (``objects/NAME``, as ``graff export`` writes them);
        those take the place of the library's objects of the same name, so the policy meets
        the objects it learned on even after the library changes."""
        options = dict(self.config.get("env_options", {}))
        shipped = self.run / SHIPPED_OBJECTS
        if "object" in options and shipped.is_dir():
            names = options["object"]
            names = [names] if isinstance(names, str) else list(names)
            options["object"] = [
                str(shipped / name) if (shipped / name / "object.json").is_file() else name
                for name in names
            ]
        return options

    def check_compatible(self, observation_space: gym.spaces.Dict) -> None:
        """Raise :class:`PolicyMismatchError` unless the env's observations fit the policy."""
        boxes = cast(dict[str, gym.spaces.Box], observation_space.spaces)
        saved_boxes = cast(dict[str, gym.spaces.Box], self.observation_space.spaces)
        mine = {k: _channels_first(v) for k, v in boxes.items()}
        theirs = {k: tuple(v.shape) for k, v in saved_boxes.items()}
        if mine != theirs:
            raise PolicyMismatchError(
                f"policy {self.run} expects observations {theirs}, but the env gives {mine}"
            )

    def reset(self) -> None:
        """Policies here are feed-forward: nothing to reset."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The action for one (un-batched) observation."""
        obs = normalize_observation(obs, self.obs_rms, self.clip_obs, self.epsilon)
        action, _ = self.policy.predict(obs, deterministic=self.deterministic)
        return action


def normalize_observation(
    obs: dict[str, np.ndarray],
    obs_rms: dict[str, RunningMeanStd] | None,
    clip_obs: float = CLIP_OBS,
    epsilon: float = EPSILON,
) -> dict[str, np.ndarray]:
    """``obs`` as the network sees it: the streams with statistics normalised and clipped,
    as VecNormalize does in training."""
    obs = dict(obs)
    if obs_rms is not None:
        for key, rms in obs_rms.items():
            obs[key] = np.clip(
                (obs[key] - rms.mean) / np.sqrt(rms.var + epsilon), -clip_obs, clip_obs
            ).astype(np.float32)
    return obs


def _training_files(path: Path) -> tuple[Path, Path, Path]:
    """(run directory, model, normaliser) of a training run or one of its checkpoints;
    anything else holding pickles is refused (:class:`UnsafePolicyError`)."""
    if path.is_dir():
        run, model, stats = path, path / "model.zip", path / "normalizer.pkl"
    else:
        in_checkpoints = path.parent.name == "checkpoints"
        run = path.parent.parent if in_checkpoints else path.parent
        model, stats = path, path.with_suffix(".pkl")
        if path.suffix != ".zip" or not (in_checkpoints or path.name == "model.zip"):
            raise UnsafePolicyError(
                f"{path}: not a checkpoint of a training run (RUN/checkpoints/step_N.zip), "
                "not loaded; give a policy folder (graff export) or a run directory"
            )
    if not is_training_run(run):
        if any((run / name).exists() for name in LEGACY_FILES) or not path.is_dir():
            raise legacy_error(run)
        raise FileNotFoundError(f"{path}: not a policy folder or a training run directory")
    if not model.is_file():
        raise FileNotFoundError(f"{model}: policy not found (has training finished?)")
    return run, model, stats


def is_training_run(folder: Path) -> bool:
    """Whether ``folder`` is a training run directory: a run config and checkpoints, and
    not a policy folder (``policy.json``)."""
    return (
        (folder / "config.json").is_file()
        and (folder / "checkpoints").is_dir()
        and not (folder / POLICY_JSON).exists()
    )


def load_pickled_policy(
    model_path: Path, stats_path: Path, device: str = "cpu"
) -> tuple[ActorCriticPolicy, dict[str, RunningMeanStd] | None, dict[str, Any], int]:
    """(policy, observation statistics, policy kwargs, env steps) from SB3's ``model.zip``
    and a pickled normaliser, as training writes them.

    This unpickles both files, which runs whatever code they carry: use it only on files you
    trust (your own training runs; a legacy policy folder being converted)."""
    model = PPO.load(model_path, device=device)
    obs_rms = pickle.loads(stats_path.read_bytes())["obs_rms"] if stats_path.is_file() else None
    return model.policy, obs_rms, dict(model.policy_kwargs), int(model.num_timesteps)


def _check_statistics(
    folder: Path, obs_rms: dict[str, RunningMeanStd], space: gym.spaces.Dict
) -> None:
    """Raise ``ValueError`` unless each stream's statistics have its shape."""
    for key, rms in obs_rms.items():
        box = space.spaces.get(key)
        if box is None or tuple(rms.mean.shape) != tuple(box.shape or ()):
            raise ValueError(f"{folder / NORMALIZER}: statistics of {key!r} do not fit the policy")


def _channels_first(space: gym.spaces.Box) -> tuple[int, ...]:
    shape = tuple(space.shape)
    return (shape[2], shape[0], shape[1]) if len(shape) == 3 else shape
