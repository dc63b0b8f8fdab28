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
    object_weights: np.ndarray | None = None
    """Probability of each of the env's objects (in its order) at a reset without an
    ``object`` option (None: uniform)."""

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

    def set_object_weights(self, weights: np.ndarray | None) -> None:
        """Draw objects with these probabilities (normalised; None: uniformly again)."""
        if weights is None:
            self.object_weights = None
            return
        weights = np.asarray(weights, dtype=float)
        if weights.ndim != 1 or not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise ConfigError(f"object weights must be finite and >= 0, got {weights}")
        if not weights.sum() > 0:
            raise ConfigError("object weights must not all be 0")
        self.object_weights = weights / weights.sum()

    def draw_object(self, rng: np.random.Generator, count: int) -> int:
        """The index of a reset's object among ``count``; draws as an unweighted env always
        has when no weights are set, so runs without them are unchanged."""
        if self.object_weights is None:
            return int(rng.integers(count))
        if len(self.object_weights) != count:
            raise ConfigError(f"{len(self.object_weights)} object weights for {count} objects")
        return int(rng.choice(count, p=self.object_weights))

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
