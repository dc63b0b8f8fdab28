"""Whether an object stays where it is put: the object on the table, the hand still."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from graff.objects.asset import ObjectAsset

REST_SECONDS = 1.0
"""How long :func:`rest_drift` leaves the object alone (simulated seconds)."""
TIPPED_DEG = 10.0
"""Tilt of the object's vertical axis above which it counts as not resting."""
MOVED_M = 0.02
"""Horizontal shift above which it counts as not resting."""


@dataclass(frozen=True)
class RestDrift:
    """How far an object left its rest pose when left alone."""

    tilt_deg: float
    """Angle between the object's vertical axis at the start and at the end."""
    shift_m: float
    """Horizontal distance its origin moved."""

    @property
    def rests(self) -> bool:
        """Whether it stayed within :data:`TIPPED_DEG` and :data:`MOVED_M`."""
        return self.tilt_deg <= TIPPED_DEG and self.shift_m <= MOVED_M


def rest_drift(asset: ObjectAsset, seconds: float = REST_SECONDS) -> RestDrift:
    """Reset the grasping task with ``asset`` at the low end of its yaw range, hold the hand
    still (zero actions, which keep the servo targets) for ``seconds`` and measure how far
    the object tipped and slid."""
    from graff.sim.grasp_env import GraspEnv

    env = GraspEnv(object=asset, obs=("proprio",), action_mode="delta")
    try:
        env.reset(seed=0, options={"yaw": env.yaw_range[0]})
        start, rotation = env.object_pose()
        still = np.zeros(env.action_space.shape or (), dtype=np.float32)
        for _ in range(max(1, round(seconds / env.dt))):
            env.step(still)
        end, turned = env.object_pose()
    finally:
        env.close()
    cosine = float(np.clip(rotation[:, 2] @ turned[:, 2], -1.0, 1.0))
    shift = float(np.linalg.norm(end[:2] - start[:2]))
    return RestDrift(float(np.degrees(np.arccos(cosine))), shift)
