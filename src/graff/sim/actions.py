"""How an action in [-1, 1] becomes actuator position targets (``action_mode``).

- ``delta`` (the paper's "delta angles"): each action moves the targets by up to
  ``action_delta`` of each actuator's control range per step.
- ``absolute`` (the authors' released code): each action is the target itself, mapped
  linearly onto the control range.
"""

from __future__ import annotations

import mujoco
import numpy as np


def delta_targets(
    targets: np.ndarray, action: np.ndarray, span: np.ndarray, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """``delta`` actions: targets moved by ``action * span``, clipped to [low, high]."""
    return np.clip(targets + action * span, low, high)


class ActionMap:
    """Maps actions to actuator controls and back for one model's control ranges."""

    def __init__(self, model: mujoco.MjModel, mode: str, delta: float) -> None:
        self.mode = mode
        self.low = model.actuator_ctrlrange[:, 0].copy()
        self.high = model.actuator_ctrlrange[:, 1].copy()
        self.half_span = 0.5 * (self.high - self.low)
        self.delta_span = delta * (self.high - self.low)

    def to_ctrl(self, action: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """The controls ``action`` commands from the current ``targets``, within range."""
        if self.mode == "delta":
            return delta_targets(targets, action, self.delta_span, self.low, self.high)
        return self.low + (action + 1.0) * self.half_span

    def to_action(self, ctrl: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """The action in [-1, 1] that commands ``ctrl`` at the next step (in ``delta`` mode a
        far ``ctrl`` is approached over several steps)."""
        ctrl = np.asarray(ctrl, dtype=np.float64)
        action = (ctrl - targets) / self.delta_span if self.mode == "delta" else self.unit(ctrl)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def unit(self, ctrl: np.ndarray) -> np.ndarray:
        """Controls scaled to [-1, 1] over each actuator's control range."""
        return (ctrl - self.low) / self.half_span - 1.0

    def clip(self, ctrl: np.ndarray) -> np.ndarray:
        """``ctrl`` clipped to the control range."""
        return np.clip(ctrl, self.low, self.high)
