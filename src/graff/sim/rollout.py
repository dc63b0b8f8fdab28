"""One episode loop and one episode record, for every caller that runs or watches episodes.

:func:`rollout` runs a policy for an episode (evaluation, videos, the expert's rehearsals);
:class:`EpisodeLog` accumulates the steps of an episode (the same record that training's
episode statistics keep step by step) and applies the task's success rule
(:func:`graff.sim.task.episode_success`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from graff.sim import task
from graff.sim.policy import Policy

REWARD_FIELDS = tuple(f"reward_{name}" for name in task.REWARD_TERMS)
"""The per-term reward entries of a step's info, summed over an episode."""


@dataclass
class EpisodeLog:
    """The steps of one episode: held flags, return, reward-term sums, last info."""

    yaw: float = float("nan")
    start_step: int = -1
    """The step of the banked state the episode started from (-1: the standard start)."""
    held: list[bool] = field(default_factory=list)
    return_: float = 0.0
    terms: dict[str, float] = field(default_factory=lambda: dict.fromkeys(REWARD_FIELDS, 0.0))
    info: dict[str, Any] = field(default_factory=dict)
    """The last step's info."""
    touched: bool = False
    """The hand touched the object at some step."""
    grabbed: bool = False
    """The thumb and another finger touched it at some step."""
    knocked: bool = False
    """It moved more than :data:`~graff.sim.task.KNOCKED_SHIFT_M` before it was first grabbed."""
    fell: bool = False
    """It fell off the table at some step."""

    def add(self, reward: SupportsFloat, info: dict[str, Any]) -> None:
        """Record one step."""
        self.held.append(bool(info["held"]))
        self.return_ += float(reward)
        for key in self.terms:
            self.terms[key] += info[key]
        self.info = info
        self.touched |= info["hand_object_contacts"] > 0
        if not self.grabbed and info.get("object_shift", 0.0) > task.KNOCKED_SHIFT_M:
            self.knocked = True
        self.grabbed |= bool(info["grabbed"])
        self.fell |= bool(info["fell"])

    @property
    def length(self) -> int:
        return len(self.held)

    @property
    def unstable(self) -> bool:
        return bool(self.info.get("unstable", False))

    def success(self, hold_steps: int = task.HOLD_STEPS) -> bool:
        """The task's episode success (held for the last ``hold_steps``, physics stable)."""
        return task.episode_success(self.held, hold_steps, unstable=self.unstable)

    def stats(self) -> dict[str, Any]:
        """The episode's summary row (training's ``episodes.csv``)."""
        return {
            "object": self.info["object"],
            "yaw": self.yaw,
            "success": self.success(),
            "held_steps": task.held_streak(self.held),
            "return": self.return_,
            **self.terms,
            "final_affordance_distance": self.info.get("affordance_distance", float("nan")),
            "length": self.length,
            "unstable": self.unstable,
            "start_step": self.start_step,
        }


@dataclass
class Rollout:
    """An episode run by :func:`rollout`: its log and the final observation."""

    log: EpisodeLog
    obs: dict[str, np.ndarray] | None


def rollout(
    env: gym.Env,
    policy: Policy,
    *,
    seed: int | None = None,
    yaw: float | None = None,
    reset: bool = True,
    max_steps: int | None = None,
    stop: Callable[[EpisodeLog], bool] | None = None,
    on_step: Callable[[EpisodeLog], None] | None = None,
) -> Rollout:
    """Run ``policy`` in ``env`` until the episode ends, ``max_steps`` steps (default: the
    env's episode length) or ``stop(log)`` is True.

    ``reset=False`` continues from the env's current state without resetting the env or
    the policy (the expert's rehearsals set both up themselves). ``on_step(log)`` is called
    after the reset (an empty log) and after each step, e.g. to record a video frame.
    """
    obs: dict[str, np.ndarray] | None = None
    log = EpisodeLog()
    if reset:
        obs, info = env.reset(seed=seed, options=None if yaw is None else {"yaw": float(yaw)})
        log.yaw = float(info.get("yaw", float("nan")))
        log.start_step = int(info.get("start_step", -1))
        policy.reset()
    if on_step is not None:
        on_step(log)
    steps = task.episode_steps(env) if max_steps is None else max_steps
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(policy.act(obs))  # type: ignore[arg-type]
        log.add(reward, info)
        if on_step is not None:
            on_step(log)
        if terminated or truncated or (stop is not None and stop(log)):
            break
    return Rollout(log=log, obs=obs)
