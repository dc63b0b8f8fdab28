"""Training curricula's hook into resets: the object's mass scale, the start-yaw band and
starts from banked states.

The env consults one :class:`ResetCurriculum` at each reset; a trainer changes it between
episodes (``GraspEnv.set_curriculum``).
Evaluation never sets it, so it always starts from the task's standard start, at the full
mass, over the whole yaw range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graff.sim.config import ConfigError
from graff.sim.start_states import StartStateBank, StartStateError


@dataclass
class ResetCurriculum:
    """The mass scale and start-yaw band the next resets use (1 and the whole range: off)."""

    mass_scale: float = 1.0
    """The object's mass (and inertia) as a multiple of the configured mass."""
    yaw_band: tuple[float, float] = (0.0, 1.0)
    """The band of each object's yaw range (fractions of it) start yaws are drawn from."""
    start_states: StartStateBank | None = None
    start_share: float = 0.0
    """The share of resets (without a ``yaw`` option) that start from a banked state."""

    def update(
        self,
        mass_scale: float | None = None,
        yaw_band: tuple[float, float] | None = None,
        start_share: float | None = None,
    ) -> None:
        """Change the given settings (each checked; None leaves one as it is)."""
        if mass_scale is not None:
            if not mass_scale > 0:
                raise ConfigError(f"mass scale must be > 0, got {mass_scale}")
            self.mass_scale = float(mass_scale)
        if yaw_band is not None:
            low, high = yaw_band
            if not 0 <= low <= high <= 1:
                raise ConfigError(
                    f"yaw band must satisfy 0 <= low <= high <= 1, got ({low}, {high})"
                )
            self.yaw_band = (float(low), float(high))
        if start_share is not None:
            if not 0.0 <= start_share <= 1.0:
                raise StartStateError(f"start-state share must be in [0, 1], got {start_share}")
            if start_share > 0 and self.start_states is None:
                raise StartStateError("a start-state share needs a start-state bank")
            self.start_share = float(start_share)

    def draw_yaw(self, rng: np.random.Generator, low: float, high: float) -> float:
        """A start yaw (degrees) uniform over the band of the range ``[low, high]``."""
        band_low, band_high = self.yaw_band
        span = high - low
        return float(rng.uniform(low + band_low * span, low + band_high * span))

    def draw_start(self, rng: np.random.Generator, object_name: str) -> int | None:
        """The bank row a reset of ``object_name`` starts from, or None (the standard start).
        Draws from ``rng`` only while a share is set, so runs without one are unchanged."""
        if self.start_states is None or self.start_share <= 0.0:
            return None
        if rng.random() >= self.start_share:
            return None
        rows = self.start_states.rows_of(object_name)
        return int(rows[rng.integers(len(rows))])
