"""The grasping task's rules, in one place: what "held" means, episode success, reward terms.

Every user (the env's reward and info, the evaluation metrics, training statistics, the
expert's rehearsal, videos) imports these instead of restating them.

- **Held** (one step): the thumb and at least one other finger (any phalanx) touch the
  object, the object does not touch the table, and its centre of mass is lifted. Palm,
  wrist, forearm and back-of-hand contacts never count: touching or flicking the object is
  not holding it.
- **Episode success**: held for the last :data:`HOLD_STEPS` steps of the episode.
- **Reward terms**: ``success`` (1 while held) and one prior term per prior
  (:data:`PRIOR_TERM`); the reward is ``sum(scale[name] * term[name])``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

EPISODE_STEPS = 200
"""Steps of an episode (10 ms each: 2 s); ``gym.make(..., max_episode_steps=N)`` changes it
through Gymnasium's TimeLimit, which :func:`episode_steps` reads."""
HOLD_STEPS = 50
"""An episode succeeds when the object is held for its last 50 steps (GRAFF, Sec. IV)."""

REWARD_TERMS = ("success", "affordance", "com")
"""Names of all reward terms (each is a field of ``RewardScales`` and ``info["reward_<name>"]``)."""

PRIOR_TERM: dict[str, str | None] = {"graff": "affordance", "com": "com", "none": None}
"""The reward term each prior adds to ``success``."""


def is_held(
    thumb_contacts: int, finger_contacts: int, object_table_contacts: int, lifted: bool
) -> bool:
    """The held rule: thumb and another finger on the object, off the table, lifted."""
    return thumb_contacts > 0 and finger_contacts > 0 and object_table_contacts == 0 and lifted


def episode_success(held: Iterable[bool], hold_steps: int = HOLD_STEPS) -> bool:
    """True when the last ``hold_steps`` entries of the per-step ``held`` flags are all True."""
    held = list(held)
    return len(held) >= hold_steps and all(held[-hold_steps:])


def held_streak(held: Iterable[bool]) -> int:
    """Consecutive held steps at the end of an episode."""
    held = list(held)
    return next((i for i, h in enumerate(reversed(held)) if not h), len(held))


def episode_steps(env: Any) -> int:
    """The episode length of an env: its TimeLimit's, else :data:`EPISODE_STEPS`."""
    spec = getattr(getattr(env, "unwrapped", env), "spec", None)
    steps = getattr(spec, "max_episode_steps", None)
    return int(steps) if steps else EPISODE_STEPS


def terms_for_prior(prior: str) -> tuple[str, ...]:
    """The reward terms active under ``prior``."""
    extra = PRIOR_TERM[prior]
    return ("success",) if extra is None else ("success", extra)
