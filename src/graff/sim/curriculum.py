"""Training curricula's hook into resets: the object's mass scale and the start-yaw band.

The env consults one :class:`ResetCurriculum` at each reset; a trainer changes it between
episodes (``GraspEnv.set_mass_scale`` / ``set_yaw_band``). Evaluation never sets it, so it
always runs at the full mass over the whole yaw range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graff.sim.config import ConfigError


@dataclass
class ResetCurriculum:
    """The mass scale and start-yaw band the next resets use (1 and the whole range: off)."""

    mass_scale: float = 1.0
    """The object's mass (and inertia) as a multiple of the configured mass."""
    yaw_band: tuple[float, float] = (0.0, 1.0)
    """The band of each object's yaw range (fractions of it) start yaws are drawn from."""

    def set_mass_scale(self, scale: float) -> None:
        if not scale > 0:
            raise ConfigError(f"mass scale must be > 0, got {scale}")
        self.mass_scale = float(scale)

    def set_yaw_band(self, low: float, high: float) -> None:
        if not 0 <= low <= high <= 1:
            raise ConfigError(f"yaw band must satisfy 0 <= low <= high <= 1, got ({low}, {high})")
        self.yaw_band = (float(low), float(high))

    def draw_yaw(self, rng: np.random.Generator, low: float, high: float) -> float:
        """A start yaw (degrees) uniform over the band of the range ``[low, high]``."""
        band_low, band_high = self.yaw_band
        span = high - low
        return float(rng.uniform(low + band_low * span, low + band_high * span))
