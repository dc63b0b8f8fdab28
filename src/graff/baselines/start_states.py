"""Record banks of start states from the scripted expert's successful episodes.

``record_start_states(["mug"], {...})`` runs :class:`~graff.baselines.expert.ScriptedExpert`
at yaws spread evenly over each object's range (:func:`graff.evaluation.protocol.protocol_yaws`)
and keeps, from each episode that succeeds, the full physics state and actuator targets at
every ``every``-th step from the start of the approach to ``after_hold`` steps after the
object is first held: states on the way to a grasp, which training episodes may start from
(:meth:`graff.sim.grasp_env.GraspEnv.set_curriculum`, ``start_states``).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import graff  # noqa: F401  (registers graff/Grasp-v0)
from graff.baselines.expert import ScriptedExpert
from graff.evaluation.protocol import protocol_yaws
from graff.sim.rollout import EpisodeLog, rollout
from graff.sim.start_states import (
    StartStateBank,
    StartStateError,
    capture_state,
    task_signature,
)

if TYPE_CHECKING:
    from graff.sim.grasp_env import GraspEnv

logger = logging.getLogger(__name__)

BANK_EPISODES = 40
"""Expert episodes per object a bank is recorded from by default."""


def record_start_states(
    objects: Sequence[str],
    env_options: dict[str, Any],
    episodes: int = BANK_EPISODES,
    seed: int = 0,
    every: int = 2,
    after_hold: int = 30,
    progress: bool = True,
) -> tuple[StartStateBank, dict[str, dict[str, int]]]:
    """A bank from the expert's successful episodes on each object, and per object the
    episodes run, kept and states banked. Raises :class:`StartStateError` when the expert
    holds an object in none of its episodes (nothing to bank)."""
    if episodes < 1 or every < 1 or after_hold < 0:
        raise StartStateError(
            f"need episodes >= 1, every >= 1 and after_hold >= 0, got {episodes}, {every}, "
            f"{after_hold}"
        )
    options = {k: v for k, v in env_options.items() if k not in ("object", "obs", "noise")}
    banks, counts = [], {}
    for name in objects:
        bank, kept = _record_object(name, options, episodes, seed, every, after_hold, progress)
        counts[bank.object_names[0]] = {"episodes": episodes, "kept": kept, "states": len(bank)}
        banks.append(bank)
    return StartStateBank.concatenate(banks), counts


class _Recorder:
    """Collects the states of one episode at every ``every``-th step until ``after_hold``
    steps after the first held one."""

    def __init__(self, env: GraspEnv, every: int, after_hold: int) -> None:
        self.env, self.every, self.after_hold = env, every, after_hold
        self.rows: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.first_held: int | None = None

    def __call__(self, log: EpisodeLog) -> None:
        step = log.length
        if self.first_held is None and log.held and log.held[-1]:
            self.first_held = step
        late = self.first_held is not None and step > self.first_held + self.after_hold
        if step > 0 and step % self.every == 0 and not late:
            state = capture_state(self.env.model, self.env.data)
            self.rows.append((step, state, self.env.data.ctrl.copy()))


def _record_object(
    name: str,
    options: dict[str, Any],
    episodes: int,
    seed: int,
    every: int,
    after_hold: int,
    progress: bool,
) -> tuple[StartStateBank, int]:
    env = gym.make("graff/Grasp-v0", object=name, **options)
    base = cast("GraspEnv", env.unwrapped)
    expert = ScriptedExpert(env)
    yaws = protocol_yaws(base.asset, episodes, base.config.yaw_range_deg)
    rows: list[tuple[float, int, np.ndarray, np.ndarray]] = []
    kept = 0
    for index, yaw in enumerate(tqdm(yaws, desc=f"bank {name}", disable=not progress)):
        recorder = _Recorder(base, every, after_hold)
        log = rollout(env, expert, seed=seed + index, yaw=float(yaw), on_step=recorder).log
        if log.success() and recorder.rows:
            kept += 1
            rows += [(float(yaw), step, state, ctrl) for step, state, ctrl in recorder.rows]
    env.close()
    logger.info("%s: %d states from %d of %d expert episodes", name, len(rows), kept, episodes)
    if not kept:
        raise StartStateError(f"the expert held {name} in none of {episodes} episodes")
    bank = StartStateBank(
        objects=np.array([base.asset.name] * len(rows)),
        yaws=np.array([r[0] for r in rows]),
        steps=np.array([r[1] for r in rows], dtype=np.int64),
        states=np.stack([r[2] for r in rows]),
        targets=np.stack([r[3] for r in rows]),
        task=task_signature(base.config),
    )
    return bank, kept
