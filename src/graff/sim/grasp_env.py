"""``graff/Grasp-v0``: lift an object off a table with the 30-DoF Adroit hand.

A faithful take on GRAFF's grasping task (Mandikal & Grauman, ICRA 2021, Sec. III-B):
position-controlled Adroit hand and arm, one free object on a table at a random yaw,
200 steps of 10 ms, reward ``alpha * R_succ + beta * R_prior``.

Observation (a Dict; streams chosen with ``obs=``):

- ``image``: egocentric camera, uint8 (H, W, C), channels last: R, G, B, depth, and with
  ``prior="graff"`` an affordance channel. Depth is ``255 * min(d, 1 m) / 1 m`` of the metric
  depth ``d``. The affordance channel is the tracked affordance points projected into the
  camera and densified with a distance transform (no extra render pass).
- ``proprio``: positions then velocities of the 30 DoF (60 floats).
- ``distances``: with ``prior="graff"``, vectors from each of the M = 10 hand points to each of
  the N = 20 affordance points (M * N * 3 floats, hand-point major); otherwise the vector
  from the palm to the object's centre of mass (3 floats).
- ``targets`` (not one of the paper's streams; only when named): the actuators' position
  targets, each scaled to [-1, 1] over its control range (30 floats). Under ``delta``
  actions they are part of the state: the gap between target and position sets how hard
  each joint pushes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from graff.objects.asset import ObjectAsset
from graff.sim import entities, rewards, task
from graff.sim.affordance_points import (
    AffordanceSource,
    GroundTruthSource,
    PointTracker,
    affordance_channel,
)
from graff.sim.camera import CameraPose, RGBDRenderer, intrinsics, make_renderer
from graff.sim.config import ConfigError, EnvConfig, reset_yaw_range

logger = logging.getLogger(__name__)

NUM_DOF = 30
DEPTH_RANGE_M = 1.0
AFFORDANCE_SIGMA_FRACTION = 1 / 32
"""Falloff of the affordance channel, as a fraction of the image height."""
FALL_HEIGHT_M = -0.05
"""``info["fell"]``: the object's centre is below this (knocked off the table). The episode
goes on to its 200 steps: ending it early would let a policy escape the (negative)
affordance reward by knocking the object off, which PPO learns within 40k steps."""
HOME_LIMIT_MARGIN = 0.01
"""The reset pose keeps each actuated joint this fraction of its range clear of its limits'
margins."""
VIDEO_SIZE = (480, 480)
_THUMB, _FINGER, _HAND, _OBJECT, _TABLE = 1, 2, 4, 8, 16
"""Geom kinds, one bit each: thumb, other fingers' phalanges, rest of the hand and arm."""
_HAND_ANY = _THUMB | _FINGER | _HAND
_THUMB_BODIES = ("thproximal", "thhub", "thmiddle", "thdistal")
_FINGER_BODIES = tuple(
    f"{finger}{phalanx}"
    for finger in ("ff", "mf", "rf", "lf")
    for phalanx in ("proximal", "middle", "distal")
)
PERTURBATION_DIRECTIONS = ("+x", "-x", "+y", "-y", "+z", "-z")
_UNSTABLE_WARNINGS = np.array(
    [
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADQVEL,
    ],
    dtype=int,
)


@dataclass
class _World:
    """One compiled scene (per object), with cached ids and lazily created renderers."""

    asset: ObjectAsset
    model: mujoco.MjModel
    data: mujoco.MjData
    object_body: int
    object_qpos: int
    hand_point_sites: np.ndarray
    geom_kind: np.ndarray
    """Per geom: _THUMB, _FINGER, _HAND, _OBJECT, _TABLE or 0."""
    ego_camera: int
    base_mass: float
    """The object's compiled mass (kg) and inertia, before any
    :meth:`GraspEnv.set_mass_scale`."""
    base_inertia: np.ndarray
    mass_scale: float = 1.0
    ego_renderer: RGBDRenderer | None = None
    video_renderer: mujoco.Renderer | None = None

    def close(self) -> None:
        for renderer in (self.ego_renderer, self.video_renderer):
            if renderer is not None:
                renderer.close()
        self.ego_renderer = self.video_renderer = None


class GraspEnv(gym.Env):
    """Adroit grasping environment; see the module docstring for spaces and reward.

    Args:
        render_mode: ``None`` or ``"rgb_array"`` (frames from a fixed third-person camera).
        affordance_source: ``"ground_truth"`` or ``"predicted"`` (the config option), or an
            object giving the affordance points at reset (overrides the configured source).
        predictor: the source of ``affordance_source="predicted"`` (Stage I's predictor);
            ``gym.make("graff/Grasp-v0", ...)`` builds it from ``affordance_checkpoint``
            (:func:`graff.envs.make_grasp_env`), so this layer never imports Stage I.
        **options: fields of :class:`~graff.sim.config.EnvConfig`.
    """

    # Gymnasium declares ``metadata`` an instance attribute, so it is not a ClassVar here.
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 100}  # noqa: RUF012

    def __init__(
        self,
        render_mode: str | None = None,
        affordance_source: AffordanceSource | str | None = None,
        predictor: AffordanceSource | None = None,
        **options: Any,
    ) -> None:
        if isinstance(affordance_source, str):  # "ground_truth" / "predicted": a config option
            options["affordance_source"] = affordance_source
            affordance_source = None
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"unknown render_mode {render_mode!r}; allowed: None, 'rgb_array'")
        self.config = EnvConfig.from_kwargs(**options)
        self.render_mode = render_mode
        self.frame_skip = self.config.frame_skip
        self.source = affordance_source or self._make_source(predictor)
        self._truth = GroundTruthSource(self.config.num_affordance_points)
        self._truth_local: np.ndarray | None = None
        self.tracker = PointTracker(
            failure_rate=self.config.noise.tracking_failure_rate,
            failure_steps=self.config.noise.tracking_failure_steps,
            noise_std=self.config.noise.points_std,
        )
        self._assets = [self._resolve(name) for name in self.config.objects]
        self._worlds: dict[int, _World] = {}
        self._world = self._get_world(0)
        self._ctrl_low = self.model.actuator_ctrlrange[:, 0].copy()
        self._ctrl_high = self.model.actuator_ctrlrange[:, 1].copy()
        self._ctrl_half_span = 0.5 * (self._ctrl_high - self._ctrl_low)
        self._delta_span = self.config.action_delta * (self._ctrl_high - self._ctrl_low)
        self._target = self._ctrl_for_qpos()
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.model.nu,), dtype=np.float32)
        self.observation_space = self._make_observation_space()
        height, width = self.config.image_size
        self._K = intrinsics(float(self.model.cam_fovy[self._world.ego_camera]), width, height)
        self.unstable_count = 0
        self._last_obs: dict[str, np.ndarray] | None = None
        self._last_info: dict[str, Any] = {}
        self._last_terms: dict[str, float] = {}
        self._rest_com_z = 0.0
        self._steps = 0
        self._reset_rng: dict[str, Any] | None = None
        self._mass_scale = 1.0
        self._yaw_band = (0.0, 1.0)

    # ---------------------------------------------------------------- set-up
    def _make_source(self, predictor: AffordanceSource | None) -> AffordanceSource:
        if self.config.affordance_source == "predicted":
            if predictor is None:
                raise ConfigError(
                    "affordance_source='predicted' needs Stage I's predictor: make the env "
                    "with gym.make('graff/Grasp-v0', ...) or pass predictor="
                )
            return predictor
        return GroundTruthSource(self.config.num_affordance_points)

    def _resolve(self, spec: str | ObjectAsset) -> ObjectAsset:
        if isinstance(spec, ObjectAsset):
            asset = spec
        else:
            from graff.objects.registry import resolve_object

            asset = resolve_object(spec, contactdb_root=self.config.contactdb_root)
        needs_truth = self.config.uses_affordances and isinstance(self.source, GroundTruthSource)
        if needs_truth and not asset.has_contact_map:
            raise ConfigError(
                f"object {asset.name!r} has no contact map, so prior='graff' needs "
                "affordance_source='predicted'"
            )
        return asset

    def _get_world(self, index: int) -> _World:
        if index not in self._worlds:
            self._worlds[index] = self._build_world(self._assets[index])
        return self._worlds[index]

    def _build_world(self, asset: ObjectAsset) -> _World:
        height, width = self.config.image_size
        render = entities.RenderSettings(
            width=max(width, VIDEO_SIZE[1]),
            height=max(height, VIDEO_SIZE[0]),
            fast=self.config.fast_render,
        )
        spec = entities.build_grasp_spec(
            asset,
            mass=self.config.mass or asset.mass,
            scale=self.config.scale or asset.scale,
            render=render,
            physics=self.config.physics,
        )
        spec.option.timestep = self.config.timestep
        model = spec.compile()
        data = mujoco.MjData(model)
        body_of_geom = model.geom_bodyid
        forearm = model.body(entities.HAND_ROOT_BODY).id
        hand_bodies = np.flatnonzero(_subtree_mask(model, forearm))
        object_body = model.body(entities.OBJECT_BODY).id
        geom_kind = np.zeros(model.ngeom, dtype=np.int8)
        geom_kind[np.isin(body_of_geom, hand_bodies)] = _HAND
        thumb = [model.body(name).id for name in _THUMB_BODIES]
        fingers = [model.body(name).id for name in _FINGER_BODIES]
        geom_kind[np.isin(body_of_geom, thumb)] = _THUMB
        geom_kind[np.isin(body_of_geom, fingers)] = _FINGER
        geom_kind[body_of_geom == object_body] = _OBJECT
        geom_kind[model.geom("table_top").id] = _TABLE
        return _World(
            asset=asset,
            model=model,
            data=data,
            object_body=object_body,
            object_qpos=int(model.jnt_qposadr[model.joint(entities.OBJECT_JOINT).id]),
            hand_point_sites=np.array([model.site(s).id for s in entities.HAND_POINT_SITES]),
            geom_kind=geom_kind,
            ego_camera=model.camera(entities.EGO_CAMERA).id,
            base_mass=float(model.body_mass[object_body]),
            base_inertia=model.body_inertia[object_body].copy(),
        )

    def _make_observation_space(self) -> spaces.Dict:
        streams: dict[str, spaces.Space] = {}
        cfg = self.config
        if "image" in cfg.obs:
            channels = 5 if cfg.uses_affordances else 4
            streams["image"] = spaces.Box(0, 255, (*cfg.image_size, channels), dtype=np.uint8)
        if "proprio" in cfg.obs:
            streams["proprio"] = spaces.Box(-np.inf, np.inf, (2 * NUM_DOF,), dtype=np.float32)
        if "distances" in cfg.obs:
            size = (
                cfg.num_hand_points * cfg.num_affordance_points * 3 if cfg.uses_affordances else 3
            )
            streams["distances"] = spaces.Box(-np.inf, np.inf, (size,), dtype=np.float32)
        if "targets" in cfg.obs:
            streams["targets"] = spaces.Box(-1.0, 1.0, (self.model.nu,), dtype=np.float32)
        return spaces.Dict(streams)

    # --------------------------------------------------------------- access
    @property
    def model(self) -> mujoco.MjModel:
        return self._world.model

    @property
    def data(self) -> mujoco.MjData:
        return self._world.data

    @property
    def asset(self) -> ObjectAsset:
        return self._world.asset

    @property
    def object_scale(self) -> float:
        return self.config.scale or self.asset.scale

    @property
    def dt(self) -> float:
        return self.model.opt.timestep * self.frame_skip

    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Object body position (3,) and rotation matrix (3, 3) in the world."""
        body = self._world.object_body
        return self.data.xpos[body].copy(), self.data.xmat[body].reshape(3, 3).copy()

    def hand_points(self) -> np.ndarray:
        """World positions (10, 3) of the M hand points (5 tips, 4 proximal phalanges, palm)."""
        return self.data.site_xpos[self._world.hand_point_sites]

    def affordance_points(self) -> np.ndarray:
        """True (noise-free, untracked) world positions of the source's N affordance points."""
        return self.tracker.true_points(*self.object_pose())

    def true_affordance_points(self) -> np.ndarray | None:
        """World positions of N ground-truth affordance points; None without a contact map."""
        if self._truth_local is None:
            return None
        position, rotation = self.object_pose()
        return self._truth_local @ rotation.T + position

    def action_for_ctrl(self, ctrl: np.ndarray) -> np.ndarray:
        """The action in [-1, 1] that commands actuator controls ``ctrl`` at the next step.

        In ``delta`` mode the target moves at most ``action_delta`` of the control range a
        step, so a far ``ctrl`` is approached over several steps.
        """
        ctrl = np.asarray(ctrl, dtype=np.float64)
        if self.config.action_mode == "delta":
            action = (ctrl - self._target) / self._delta_span
        else:
            action = self._unit_ctrl(ctrl)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def _unit_ctrl(self, ctrl: np.ndarray) -> np.ndarray:
        """Controls scaled to [-1, 1] over each actuator's control range."""
        return (ctrl - self._ctrl_low) / self._ctrl_half_span - 1.0

    def ctrl_for_action(self, action: np.ndarray) -> np.ndarray:
        """The actuator controls an action in [-1, 1] commands (the targets, in ``delta`` mode
        moved from the current ones), clipped to the control range."""
        if self.config.action_mode == "delta":
            return delta_targets(
                self._target, action, self._delta_span, self._ctrl_low, self._ctrl_high
            )
        return self._ctrl_low + (action + 1.0) * self._ctrl_half_span

    @property
    def yaw_range(self) -> tuple[float, float]:
        """The reset yaw range (degrees) of the current object: the override, or its own."""
        return reset_yaw_range(self.asset, self.config.yaw_range_deg)

    def hold_action(self) -> np.ndarray:
        """The action that holds the arm and hand at their current joint positions."""
        joint_ids = self.model.actuator_trnid[:, 0]
        qpos = self.data.qpos[self.model.jnt_qposadr[joint_ids]]
        return self.action_for_ctrl(qpos)

    # ----------------------------------------------------------------- API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        self._reset_rng = dict(self.np_random.bit_generator.state)  # a copy
        options = dict(options or {})
        unknown = set(options) - {"yaw", "object"}
        if unknown:
            raise ConfigError(f"unknown reset option(s) {sorted(unknown)}; allowed: yaw, object")
        self._world = self._get_world(self._choose_object(options.get("object")))
        self._apply_mass_scale()
        if "yaw" in options:
            yaw = float(options["yaw"])
        else:
            low, high = self.yaw_range
            band_low, band_high = self._yaw_band
            span = high - low
            yaw = float(self.np_random.uniform(low + band_low * span, low + band_high * span))
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        self._move_inside_limits()
        adr = self._world.object_qpos
        data.qpos[adr : adr + 3] = [0.0, 0.0, entities.TABLE_TOP_Z]
        half = np.deg2rad(yaw) / 2
        data.qpos[adr + 3 : adr + 7] = [np.cos(half), 0.0, 0.0, np.sin(half)]
        self._target = self._ctrl_for_qpos()
        data.ctrl[:] = self._target
        mujoco.mj_forward(model, data)
        self._rest_com_z = float(data.xipos[self._world.object_body, 2])
        self._warnings_seen = self._warning_count()
        self._steps = 0
        self._truth_local = (
            self._truth.points_at_reset(self) if self.asset.has_contact_map else None
        )
        self.tracker.reset(self.source.points_at_reset(self), *self.object_pose())
        state = self._measure(track=False)
        obs = self._observe(state)
        self._last_obs = obs
        self._last_terms = self._reward_terms(state)
        info = self._info(state, terms={})
        info["yaw"] = yaw
        return obs, info

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        if self.config.noise.action_std > 0:
            noise = self.np_random.normal(0.0, self.config.noise.action_std, size=action.shape)
            action = np.clip(action + noise, -1.0, 1.0)
        if not np.all(np.isfinite(action)):
            raise ValueError("action contains NaN or Inf")
        self._target = self.ctrl_for_action(action)
        self.data.ctrl[:] = self._target
        self._steps += 1
        try:
            mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        except mujoco.FatalError as err:  # e.g. the arena overflows: count it, end the episode
            return self._unstable_transition(str(err))
        if self._is_unstable():
            return self._unstable_transition("NaN/Inf or a bad-acceleration warning")
        state = self._measure(track=True)
        terms = self._reward_terms(state)
        self._last_terms = terms
        obs = self._observe(state)
        self._last_obs = obs
        return obs, self._reward(terms), False, False, self._info(state, terms)

    def set_mass_scale(self, scale: float) -> None:
        """Scale the object's mass (and inertia) by ``scale`` from the next reset on, e.g.
        for a training curriculum; 1 is the configured mass."""
        if not scale > 0:
            raise ConfigError(f"mass scale must be > 0, got {scale}")
        self._mass_scale = float(scale)

    def set_yaw_band(self, low: float, high: float) -> None:
        """Draw start yaws from the band ``[low, high]`` of each object's yaw range
        (fractions of it) from the next reset on, e.g. for a training curriculum; ``(0, 1)``
        is the whole range. A ``yaw`` reset option ignores it."""
        if not 0 <= low <= high <= 1:
            raise ConfigError(f"yaw band must satisfy 0 <= low <= high <= 1, got ({low}, {high})")
        self._yaw_band = (float(low), float(high))

    @property
    def object_mass(self) -> float:
        """The current object's mass in kg, as simulated."""
        return float(self.model.body_mass[self._world.object_body])

    def _apply_mass_scale(self) -> None:
        world = self._world
        if world.mass_scale == self._mass_scale:
            return
        body = world.object_body
        world.model.body_mass[body] = world.base_mass * self._mass_scale
        world.model.body_inertia[body] = world.base_inertia * self._mass_scale
        mujoco.mj_setConst(world.model, world.data)  # the solver's mass-dependent constants
        world.mass_scale = self._mass_scale

    def resume_state(self) -> dict[str, Any]:
        """What a resumed training run restores: whether the episode has not stepped yet and
        the random state that, restored before a reset, replays it (the state this episode's
        reset drew from at its first step, the current one later)."""
        at_start = self._steps == 0 and self._reset_rng is not None
        rng = self._reset_rng if at_start else self.np_random.bit_generator.state
        return {"at_episode_start": at_start, "rng": rng}

    def restore_rng(self, rng: dict[str, Any]) -> None:
        """Continue from a :meth:`resume_state` random state."""
        self.np_random.bit_generator.state = rng

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        world = self._world
        if world.video_renderer is None:
            world.video_renderer = make_renderer(world.model, *VIDEO_SIZE)
        world.video_renderer.update_scene(world.data, camera=entities.THIRD_PERSON_CAMERA)
        return world.video_renderer.render()

    def close(self) -> None:
        for world in self._worlds.values():
            world.close()

    # --------------------------------------------------------- perturbation
    def perturb(self, direction: int | str, force: float = 1.0, steps: int = 50) -> dict[str, Any]:
        """Push the object with a constant force along one of six axes, holding the controls.

        Used by the stability metric (the frozen-control protocol). Returns ``{"held": bool,
        "held_steps": int}``: held is True when the object stayed held
        (:func:`graff.sim.task.is_held`) for all ``steps`` env steps.
        """
        body = self._world.object_body
        held_steps = 0
        try:
            self.apply_force(direction, force)
            for _ in range(steps):
                try:
                    mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
                except mujoco.FatalError as err:
                    logger.warning("perturbation of %s failed: %s", self.asset.name, err)
                    break
                if self._is_unstable():
                    break
                state = self._measure(track=False)
                if not state.held:
                    break
                held_steps += 1
        finally:
            self.data.xfrc_applied[body, :] = 0.0
        return {"held": held_steps == steps, "held_steps": held_steps}

    def apply_force(self, direction: int | str, force: float) -> None:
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
        body = self._world.object_body
        self.data.xfrc_applied[body, :] = 0.0
        self.data.xfrc_applied[body, :3] = force * axis

    # -------------------------------------------------------------- internals
    def _choose_object(self, name: str | None) -> int:
        if name is None:
            return int(self.np_random.integers(len(self._assets)))
        names = [a.name for a in self._assets]
        if name not in names:
            raise ConfigError(f"object {name!r} is not in this env; allowed: {', '.join(names)}")
        return names.index(name)

    def _move_inside_limits(self) -> None:
        """Start every actuated joint clear of its limits' margins (by :data:`HOME_LIMIT_MARGIN`
        of its range).

        The model's home pose has several joints at a limit, where the limit constraint
        (active within the joint's margin) pushes them out: the pose would drift under a held
        target.
        """
        model, data = self.model, self.data
        joints = model.actuator_trnid[:, 0]
        limited = model.jnt_limited[joints].astype(bool)
        low, high = model.jnt_range[joints].T
        margin = model.jnt_margin[joints] + HOME_LIMIT_MARGIN * (high - low)
        adr = model.jnt_qposadr[joints]
        q = data.qpos[adr]
        data.qpos[adr] = np.where(limited, np.clip(q, low + margin, high - margin), q)

    def _ctrl_for_qpos(self) -> np.ndarray:
        joint_ids = self.model.actuator_trnid[:, 0]
        qpos = self.data.qpos[self.model.jnt_qposadr[joint_ids]]
        return np.clip(qpos, self._ctrl_low, self._ctrl_high)

    def _warning_count(self) -> int:
        return int(self.data.warning.number[_UNSTABLE_WARNINGS].sum())

    def _is_unstable(self) -> bool:
        data = self.data
        count = self._warning_count()
        bad = count > self._warnings_seen
        self._warnings_seen = count
        return bad or not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all())

    def _unstable_transition(self, reason: str):
        """End the episode by truncation (the value is bootstrapped, not zeroed), paying the
        prior term of the last good state: breaking the physics is never an escape."""
        self.unstable_count += 1
        logger.warning(
            "simulation unstable (object %s, step %d: %s): episode truncated; %d so far",
            self.asset.name,
            self._steps,
            reason,
            self.unstable_count,
        )
        mujoco.mj_resetData(self.model, self.data)  # leave no NaN behind
        mujoco.mj_forward(self.model, self.data)
        self._warnings_seen = self._warning_count()
        terms = {name: value for name, value in self._last_terms.items() if name != "success"}
        terms["success"] = 0.0
        info = {**self._last_info, "unstable": True, "success": False, "held": False}
        info.update(grabbed=False, lifted=False)
        info.update({f"reward_{name}": value for name, value in terms.items()})
        assert self._last_obs is not None  # set by reset(), before any step
        obs = {key: value.copy() for key, value in self._last_obs.items()}  # never shared
        return obs, self._reward(terms), False, True, info

    def _measure(self, track: bool) -> _State:
        """Everything the reward, observation and info need, computed once per step."""
        world, data = self._world, self.data
        body = world.object_body
        position = data.xpos[body].copy()
        rotation = data.xmat[body].reshape(3, 3)
        affordance = self.tracker.true_points(position, rotation)
        tracked = self.tracker.update(affordance, self.np_random) if track else self.tracker.tracked
        hand = data.site_xpos[world.hand_point_sites]
        pair = world.geom_kind[data.contact.geom]  # one bit per kind, OR-ed over the pair
        pair = pair[:, 0] | pair[:, 1]
        touches_object = (pair & _OBJECT).astype(bool) & ~(pair & _TABLE).astype(bool)
        hand_object = int(np.count_nonzero(touches_object & (pair & _HAND_ANY).astype(bool)))
        thumb_object = int(np.count_nonzero(pair == _THUMB | _OBJECT))
        finger_object = int(np.count_nonzero(pair == _FINGER | _OBJECT))
        object_table = int(np.count_nonzero(pair == _OBJECT | _TABLE))
        com = data.xipos[body].copy()
        prior_distance = rewards.chamfer_distance(hand, affordance)
        if self._truth_local is None:
            affordance_distance = float("nan")
        elif isinstance(self.source, GroundTruthSource):
            affordance_distance = prior_distance
        else:
            truth = self._truth_local @ rotation.T + position
            affordance_distance = rewards.chamfer_distance(hand, truth)
        lifted = bool(object_table == 0 and com[2] - self._rest_com_z > self.config.lift_height)
        return _State(
            hand_points=hand,
            affordance_points=affordance,
            tracked_points=tracked,
            object_com=com,
            hand_object_contacts=hand_object,
            thumb_contacts=thumb_object,
            finger_contacts=finger_object,
            object_table_contacts=object_table,
            grabbed=thumb_object > 0 and finger_object > 0,
            lifted=lifted,
            held=task.is_held(thumb_object, finger_object, object_table, lifted),
            prior_distance=prior_distance,
            affordance_distance=affordance_distance,
        )

    def _reward(self, terms: dict[str, float]) -> float:
        return float(
            sum(getattr(self.config.reward, name) * value for name, value in terms.items())
        )

    def _reward_terms(self, state: _State) -> dict[str, float]:
        cfg = self.config
        terms = {"success": rewards.success_reward(state.held)}
        if cfg.prior == "graff":
            terms["affordance"] = rewards.hinge_distance_penalty(
                state.prior_distance, cfg.distance_threshold
            )
        elif cfg.prior == "com":
            terms["com"] = rewards.com_reward(
                state.hand_points[-1], state.object_com, cfg.distance_threshold
            )
        return terms

    def _info(self, state: _State, terms: dict[str, float]) -> dict[str, Any]:
        info = {
            "grabbed": state.grabbed,
            "lifted": state.lifted,
            "held": state.held,
            "success": state.held,
            "hand_object_contacts": state.hand_object_contacts,
            "thumb_contacts": state.thumb_contacts,
            "finger_contacts": state.finger_contacts,
            "object_table_contacts": state.object_table_contacts,
            **{f"reward_{name}": terms.get(name, 0.0) for name in task.REWARD_TERMS},
            "affordance_distance": state.affordance_distance,
            "palm_com_distance": float(np.linalg.norm(state.hand_points[-1] - state.object_com)),
            "tracking_frozen": self.tracker.frozen,
            "fell": bool(state.object_com[2] < FALL_HEIGHT_M),
            "unstable": False,
            "object": self.asset.name,
        }
        self._last_info = info
        return info

    def _observe(self, state: _State) -> dict[str, np.ndarray]:
        cfg, noise, data = self.config, self.config.noise, self.data
        obs: dict[str, np.ndarray] = {}
        if "image" in cfg.obs:
            obs["image"] = self._image(state.tracked_points)
        if "proprio" in cfg.obs:
            proprio = np.concatenate([data.qpos[:NUM_DOF], data.qvel[:NUM_DOF]])
            if noise.proprio_std > 0:
                proprio = proprio + self.np_random.normal(0.0, noise.proprio_std, proprio.shape)
            obs["proprio"] = proprio.astype(np.float32)
        if "distances" in cfg.obs:
            if cfg.uses_affordances:
                vectors = state.tracked_points[None, :, :] - state.hand_points[:, None, :]
            else:
                vectors = state.object_com - state.hand_points[-1]
            obs["distances"] = vectors.astype(np.float32).ravel()
        if "targets" in cfg.obs:
            obs["targets"] = np.clip(self._unit_ctrl(self._target), -1.0, 1.0).astype(np.float32)
        return obs

    def render_egocentric(self) -> tuple[np.ndarray, np.ndarray, CameraPose, np.ndarray]:
        """Egocentric RGB (H, W, 3), metric depth (H, W), camera pose and intrinsics K."""
        world = self._world
        if world.ego_renderer is None:
            world.ego_renderer = RGBDRenderer(world.model, *self.config.image_size)
        world.ego_renderer.update_scene(world.data, camera=world.ego_camera)
        rgb, depth = world.ego_renderer.render_rgbd()
        return rgb, depth, CameraPose.of(world.data, world.ego_camera), self._K

    def _image(self, tracked_points: np.ndarray) -> np.ndarray:
        cfg = self.config
        rgb, depth, pose, K = self.render_egocentric()
        depth_u8 = (255.0 * np.clip(depth / DEPTH_RANGE_M, 0.0, 1.0)).astype(np.uint8)
        channels = [rgb, depth_u8[..., None]]
        if cfg.noise.pixel_amplitude > 0:
            stacked = np.concatenate(channels, axis=-1).astype(np.float32)
            stacked += self.np_random.uniform(
                -cfg.noise.pixel_amplitude, cfg.noise.pixel_amplitude, stacked.shape
            )
            channels = [np.clip(stacked, 0, 255).astype(np.uint8)]
        if cfg.uses_affordances:
            height, width = cfg.image_size
            sigma = max(1.0, height * AFFORDANCE_SIGMA_FRACTION)
            channel = affordance_channel(tracked_points, pose, K, height, width, sigma)
            channels.append(channel[..., None])
        return np.concatenate(channels, axis=-1)


class _State(NamedTuple):
    """Quantities measured once per step (world frame, metres)."""

    hand_points: np.ndarray
    affordance_points: np.ndarray
    tracked_points: np.ndarray
    object_com: np.ndarray
    hand_object_contacts: int
    thumb_contacts: int
    finger_contacts: int
    object_table_contacts: int
    grabbed: bool
    """Thumb and another finger touch the object."""
    lifted: bool
    held: bool
    """The task's held rule (:func:`graff.sim.task.is_held`)."""
    prior_distance: float
    """Chamfer distance hand points to the source's affordance points (the reward's)."""
    affordance_distance: float
    """Chamfer distance hand points to the ground-truth affordance points (NaN if unknown)."""


def delta_targets(
    targets: np.ndarray, action: np.ndarray, span: np.ndarray, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """``delta`` actions: targets moved by ``action * span``, clipped to [low, high]."""
    return np.clip(targets + action * span, low, high)


def _subtree_mask(model: mujoco.MjModel, root: int) -> np.ndarray:
    """Bool per body: True for ``root`` and its descendants."""
    mask = np.zeros(model.nbody, dtype=bool)
    mask[root] = True
    for body in range(root + 1, model.nbody):
        mask[body] = mask[model.body_parentid[body]]
    return mask
