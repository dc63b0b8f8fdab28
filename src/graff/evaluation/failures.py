"""Why an episode failed: one reason per unsuccessful episode, from its :class:`EpisodeLog`.

The reasons, checked in this order (the first that applies):

- ``unstable``: the simulation broke (the episode was truncated).
- ``fell``: the object fell off the table.
- ``knocked``: the object was pushed or toppled before the hand first grabbed it (a
  collision on the approach).
- ``missed``: the hand never touched the object.
- ``no_grip``: it touched the object but never with the thumb and another finger together.
- ``no_lift``: it gripped the object but never held it off the table.
- ``slip``: it held the object, then lost it.
- ``late``: it holds the object at the end, but not for the last ``hold_steps`` steps.
"""

from __future__ import annotations

from graff.sim import task
from graff.sim.rollout import EpisodeLog

FAILURE_REASONS = ("unstable", "fell", "knocked", "missed", "no_grip", "no_lift", "slip", "late")
"""Every value :func:`failure_reason` returns, in the order it checks them."""


def failure_reason(log: EpisodeLog, hold_steps: int = task.HOLD_STEPS) -> str | None:
    """The first reason of :data:`FAILURE_REASONS` that applies (None: the episode succeeded)."""
    if log.success(hold_steps):
        return None
    if log.unstable:
        return "unstable"
    if log.fell:
        return "fell"
    if log.knocked:
        return "knocked"
    if not log.touched:
        return "missed"
    if not log.grabbed:
        return "no_grip"
    if not any(log.held):
        return "no_lift"
    return "late" if log.held[-1] else "slip"
