"""The observation streams of ``graff/Grasp-v0`` (see :mod:`graff.sim.grasp_env`).

:func:`observation_space` declares them; :func:`observe` computes them from one step's
:class:`~graff.sim.task.StepState`, the simulator's state and the actuator targets.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from gymnasium import spaces

from graff.sim.affordance_points import affordance_channel
from graff.sim.camera import CameraPose
from graff.sim.config import EnvConfig

if TYPE_CHECKING:
    from graff.sim.task import StepState
    from graff.sim.world import World

NUM_DOF = 30
DEPTH_RANGE_M = 1.0
AFFORDANCE_SIGMA_FRACTION = 1 / 32
"""Falloff of the affordance channel, as a fraction of the image height."""


def observation_space(config: EnvConfig, num_actuators: int) -> spaces.Dict:
    """The Dict space of the streams ``config.obs`` names."""
    streams: dict[str, spaces.Space] = {}
    if "image" in config.obs:
        channels = 5 if config.uses_affordances else 4
        streams["image"] = spaces.Box(0, 255, (*config.image_size, channels), dtype=np.uint8)
    if "proprio" in config.obs:
        streams["proprio"] = spaces.Box(-np.inf, np.inf, (2 * NUM_DOF,), dtype=np.float32)
    if "distances" in config.obs:
        pairs = config.num_hand_points * config.num_affordance_points
        size = pairs * 3 if config.uses_affordances else 3
        streams["distances"] = spaces.Box(-np.inf, np.inf, (size,), dtype=np.float32)
    if "targets" in config.obs:
        streams["targets"] = spaces.Box(-1.0, 1.0, (num_actuators,), dtype=np.float32)
    return spaces.Dict(streams)


def observe(
    config: EnvConfig,
    world: World,
    state: StepState,
    unit_targets: np.ndarray | None,
    intrinsics: np.ndarray,
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """The observation of one step; ``unit_targets`` are the targets scaled to [-1, 1]
    (needed only with the ``targets`` stream)."""
    noise, data = config.noise, world.data
    obs: dict[str, np.ndarray] = {}
    if "image" in config.obs:
        obs["image"] = egocentric_image(config, world, state.tracked_points, intrinsics, rng)
    if "proprio" in config.obs:
        proprio = np.concatenate([data.qpos[:NUM_DOF], data.qvel[:NUM_DOF]])
        if noise.proprio_std > 0:
            proprio = proprio + rng.normal(0.0, noise.proprio_std, proprio.shape)
        obs["proprio"] = proprio.astype(np.float32)
    if "distances" in config.obs:
        if config.uses_affordances:
            vectors = state.tracked_points[None, :, :] - state.hand_points[:, None, :]
        else:
            vectors = state.object_com - state.hand_points[-1]
        obs["distances"] = vectors.astype(np.float32).ravel()
    if "targets" in config.obs:
        assert unit_targets is not None  # given whenever the stream is on
        obs["targets"] = np.clip(unit_targets, -1.0, 1.0).astype(np.float32)
    return obs


def egocentric_image(
    config: EnvConfig,
    world: World,
    tracked_points: np.ndarray,
    intrinsics: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """RGB, depth (``255 * min(d, 1 m) / 1 m``) and, with affordances, the channel of the
    tracked points projected into the egocentric camera."""
    height, width = config.image_size
    rgb, depth = world.ego_rgbd(height, width)
    depth_u8 = (255.0 * np.clip(depth / DEPTH_RANGE_M, 0.0, 1.0)).astype(np.uint8)
    channels = [rgb, depth_u8[..., None]]
    amplitude = config.noise.pixel_amplitude
    if amplitude > 0:
        stacked = np.concatenate(channels, axis=-1).astype(np.float32)
        stacked += rng.uniform(-amplitude, amplitude, stacked.shape)
        channels = [np.clip(stacked, 0, 255).astype(np.uint8)]
    if config.uses_affordances:
        sigma = max(1.0, height * AFFORDANCE_SIGMA_FRACTION)
        pose = CameraPose.of(world.data, world.ego_camera)
        channel = affordance_channel(tracked_points, pose, intrinsics, height, width, sigma)
        channels.append(channel[..., None])
    return np.concatenate(channels, axis=-1)
