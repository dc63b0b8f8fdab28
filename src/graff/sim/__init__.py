"""The grasping world: MjSpec scene entities, the graff/Grasp-v0 env, rewards, cameras.

MuJoCo's warnings (e.g. an unstable simulation) go to Python's logging, not to a
MUJOCO_LOG.TXT file in the working directory; the env also counts and reports them.
"""

from __future__ import annotations

import logging

import mujoco

_mujoco_logger = logging.getLogger("mujoco")


def _log_mujoco_warning(message: str) -> None:
    _mujoco_logger.warning(message.strip())


mujoco.set_mju_user_warning(_log_mujoco_warning)
