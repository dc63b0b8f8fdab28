"""Why an episode failed: one reason per unsuccessful episode, from its :class:`EpisodeLog`.

The reason names the last stage of a grasp the episode reached, checked in this order (the
first that applies):

- ``unstable``: the simulation broke (the episode was truncated).
- ``fell``: the object fell off the table.
- ``slip``: the hand held the object, then lost it.
- ``late``: it holds the object at the end, but not for the last ``hold_steps`` steps.
- ``no_lift``: it gripped the object (thumb and another finger) but never held it off the
  table.
- ``knocked``: it never gripped the object, which was pushed or toppled (its centre moved
  more than :data:`~graff.sim.task.KNOCKED_SHIFT_M`) before any grip: a collision on the
  approach, or an object that does not stand.
- ``no_grip``: it touched the object, never with the thumb and another finger together.
- ``missed``: it never touched the object.
"""

from __future__ import annotations

from graff.sim import task
from graff.sim.rollout import EpisodeLog

FAILURE_REASONS = ("unstable", "fell", "slip", "late", "no_lift", "knocked", "no_grip", "missed")
"""Every value :func:`failure_reason` returns, in the order it checks them."""


def failure_reason(log: EpisodeLog, hold_steps: int = task.HOLD_STEPS) -> str | None:
    """The first reason of :data:`FAILURE_REASONS` that applies (None: the episode succeeded)."""
    if log.success(hold_steps):
        return None
    if log.unstable:
        return "unstable"
    if log.fell:
        return "fell"
    if any(log.held):
        return "late" if log.held[-1] else "slip"
    if log.grabbed:
        return "no_lift"
    if log.knocked:
        return "knocked"
    return "no_grip" if log.touched else "missed"
