"""The stability test (GRAFF, Sec. IV): push a held object with a constant force along six
axes and see whether the grasp survives.

Two protocols: :func:`stability_test` (the paper's text: controls held, each direction
pushed afresh from the end state) and :func:`stability_test_with_policy` (the authors'
code: the policy keeps acting while the six pushes follow one another).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import mujoco
import numpy as np

from graff.sim.policy import Policy

if TYPE_CHECKING:
    from graff.sim.grasp_env import GraspEnv

logger = logging.getLogger(__name__)

PERTURBATION_DIRECTIONS = ("+x", "-x", "+y", "-y", "+z", "-z")


def apply_force(env: GraspEnv, direction: int | str, force: float) -> None:
    """Push the object with a constant force (N) along one of six axes from now until the
    next call or reset (``force=0`` removes it)."""
    if isinstance(direction, str):
        if direction not in PERTURBATION_DIRECTIONS:
            allowed = ", ".join(PERTURBATION_DIRECTIONS)
            raise ValueError(f"unknown direction {direction!r}; allowed: {allowed}")
        direction = PERTURBATION_DIRECTIONS.index(direction)
    if not 0 <= direction < 6:
        raise ValueError(f"direction index must be in 0..5, got {direction}")
    axis = np.zeros(3)
    axis[direction // 2] = 1.0 if direction % 2 == 0 else -1.0
    env.data.xfrc_applied[env.object_body, :] = 0.0
    env.data.xfrc_applied[env.object_body, :3] = force * axis


def perturb(
    env: GraspEnv, direction: int | str, force: float = 1.0, steps: int = 50
) -> dict[str, Any]:
    """Push the object along one axis for ``steps`` env steps, holding the controls.

    Returns ``{"held": bool, "held_steps": int}``: held is True when the object stayed held
    (:func:`graff.sim.task.is_held`) for all ``steps`` steps.
    """
    held_steps = 0
    try:
        apply_force(env, direction, force)
        for _ in range(steps):
            try:
                mujoco.mj_step(env.model, env.data, nstep=env.frame_skip)
            except mujoco.FatalError as err:
                logger.warning("perturbation of %s failed: %s", env.asset.name, err)
                break
            if env.instability.check(env.data) or not env.measure(track=False).held:
                break
            held_steps += 1
    finally:
        env.data.xfrc_applied[env.object_body, :] = 0.0
    return {"held": held_steps == steps, "held_steps": held_steps}


def stability_test(env: gym.Env, force: float, steps: int) -> bool:
    """Push the held object along each of the six axes, each from the same state, controls
    held (the paper's protocol)."""
    unwrapped = cast("GraspEnv", env.unwrapped)
    model, data = unwrapped.model, unwrapped.data
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    try:
        for direction in range(6):
            mujoco.mj_setState(model, data, state, spec)
            mujoco.mj_forward(model, data)
            if not perturb(unwrapped, direction, force=force, steps=steps)["held"]:
                return False
        return True
    finally:
        mujoco.mj_setState(model, data, state, spec)
        mujoco.mj_forward(model, data)


def stability_test_with_policy(
    env: gym.Env, policy: Policy, obs: dict[str, np.ndarray], force: float, steps: int
) -> bool:
    """Push the held object along each of the six axes in turn while the policy keeps acting
    (the authors' protocol); stable if it stays held through all six pushes."""
    unwrapped = cast("GraspEnv", env.unwrapped)
    try:
        for direction in range(6):
            apply_force(unwrapped, direction, force)
            for _ in range(steps):
                obs, _, _, _, info = unwrapped.step(policy.act(obs))
                if info["unstable"] or not info["held"]:
                    return False
        return True
    finally:
        apply_force(unwrapped, 0, 0.0)
