"""Load a trained policy and act with it, e.g. for evaluation in a fresh process."""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO

from graff.io import read_json
from graff.policy.export import SHIPPED_OBJECTS

CLIP_OBS = 10.0  # VecNormalize's default clipping, used in training


class PolicyMismatchError(ValueError):
    """A saved policy does not fit the environment it is asked to act in."""


class TrainedPolicy:
    """A saved PPO policy with its observation normaliser; ``act(obs)`` is deterministic.

    Args:
        run: a run directory (uses its final ``model.zip``) or a checkpoint ``.zip``.
    """

    def __init__(self, run: str | Path, device: str = "cpu", deterministic: bool = True) -> None:
        path = Path(run)
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such run directory or policy file")
        if path.is_dir():
            self.run = path
            model_path, stats_path = path / "model.zip", path / "normalizer.pkl"
        else:
            self.run = path.parent.parent if path.parent.name == "checkpoints" else path.parent
            model_path, stats_path = path, path.with_suffix(".pkl")
        if not model_path.is_file():
            raise FileNotFoundError(f"{model_path}: policy not found (has training finished?)")
        # One observation at a time: extra threads only contend with the simulator.
        torch.set_num_threads(1)
        self.model = PPO.load(model_path, device=device)
        self.obs_rms = (
            pickle.loads(stats_path.read_bytes())["obs_rms"] if stats_path.is_file() else None
        )
        self.deterministic = deterministic
        config = self.run / "config.json"
        self.config: dict[str, Any] = read_json(config, "run config") if config.is_file() else {}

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
        saved = cast(gym.spaces.Dict, self.model.observation_space)
        boxes = cast(dict[str, gym.spaces.Box], observation_space.spaces)
        saved_boxes = cast(dict[str, gym.spaces.Box], saved.spaces)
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
        obs = dict(obs)
        if self.obs_rms is not None:
            for key, rms in self.obs_rms.items():
                obs[key] = np.clip(
                    (obs[key] - rms.mean) / np.sqrt(rms.var + 1e-8), -CLIP_OBS, CLIP_OBS
                ).astype(np.float32)
        action, _ = self.model.predict(obs, deterministic=self.deterministic)
        return action


def _channels_first(space: gym.spaces.Box) -> tuple[int, ...]:
    shape = tuple(space.shape)
    return (shape[2], shape[0], shape[1]) if len(shape) == 3 else shape
