"""graff: dexterous grasping with object-centric visual affordances (GRAFF, ICRA 2021).

Importing graff registers the Gymnasium environment ``graff/Grasp-v0``. On a Linux machine
without a display, it also selects MuJoCo's headless EGL renderer unless ``MUJOCO_GL`` is set.
"""

from __future__ import annotations

import os
import sys

import gymnasium as gym

if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

ENV_ID = "graff/Grasp-v0"

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="graff.envs:make_grasp_env",
        max_episode_steps=200,  # graff.sim.task.EPISODE_STEPS (not imported: keeps import light)
    )

__all__ = ["ENV_ID", "__version__"]
