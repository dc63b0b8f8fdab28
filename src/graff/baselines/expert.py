"""A scripted grasping expert with privileged state: graff's physics check.

:class:`ScriptedExpert` reads the object's pose, its geometry and the ground-truth affordance
points from the environment (``env.unwrapped``) and grasps from above in five phases:

1. **approach**: the palm moves (joint-space interpolation to an inverse-kinematics
   solution) to a pre-grasp pose above the grasp, palm down, fingers and thumb pre-shaped to
   point down on either side of the grasp centre;
2. **descend**: the palm moves straight down until the tips skim the table (or the palm
   clears the object's top), then settles;
3. **close**: fingertips and thumb tip sweep level towards each other across the object
   (the palm rises and falls with the fingers' arc so the tips stay at the same height);
4. **squeeze**: the distal joints and the thumb flex past contact: the servo errors set the
   grip force;
5. **lift**: the palm rises straight up and holds until the episode ends.

Where to grasp is planned once per episode (:func:`grasp_candidates`): among candidate
centres on the affordance region and hand yaws the arm can reach, the planner prefers those
whose object cross-section fits between the open tips and whose tips descend clear of the
object, nearest the object's centre of mass, and for an elongated region (a handle) a palm
lying across it. Geometry alone cannot tell which grasp will hold (a handle slips, a heavy
head tips the object), so the expert *rehearses*: it runs the best-ranked distinct grasps,
in turn, in a noise-free copy of the scene from the episode's first state, and executes the
first one that lifts and holds the object (the best-ranked one if none does). Nothing is
tuned per object.

The arm is driven with MuJoCo's Jacobians: damped least squares on the six arm joints and the
two wrist joints (``mj_jac`` on a point of the palm), solved on a scratch
:class:`mujoco.MjData`, so the controller never touches the simulation state.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import mujoco
import numpy as np

from graff.sim import entities, task

if TYPE_CHECKING:
    from graff.sim.grasp_env import GraspEnv

ARM_JOINTS = ("ARTx", "ARTy", "ARTz", "ARRx", "ARRy", "ARRz", "WRJ1", "WRJ0")
"""Joints the inverse kinematics moves: the 6-DoF arm and the 2-DoF wrist."""

PALM_BODY = "palm"
PALM_HALF_THICKNESS = 0.011
"""Half thickness (m) of the Adroit palm's collision box: the palm surface is at y = -this."""
PALM_FOOTPRINT = ((-0.05, 0.05), (-0.01, 0.10))
"""Palm extent (m) along the palm frame's x and z axes."""

NEUTRAL_PALM = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
"""World-from-palm rotation of the hand at rest: fingers along world +y, palm facing down.

Palm frame: x across the palm (towards the thumb), y out of the back of the hand (the palm
faces -y), z along the fingers."""

FINGERS = ("FF", "MF", "RF", "LF")
TIP_SITES = ("S_fftip", "S_mftip", "S_rftip", "S_lftip", "S_thtip")
TIP_BODIES = ("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal")
MAX_VERTICES = 4000
"""Object vertices the planner considers (an even subsample of the visual mesh)."""


def _hand(
    fingers: tuple[float, float, float], thumb: tuple[float, float, float, float, float]
) -> dict[str, float]:
    """Joint targets: the same (J2, J1, J0) flexion for every finger, thumb (THJ4..THJ0)."""
    hand = {f"{f}J{k}": v for f in FINGERS for k, v in zip((2, 1, 0), fingers, strict=True)}
    hand.update({f"{f}J3": 0.0 for f in FINGERS}, LFJ4=0.0)
    hand.update({f"THJ{k}": v for k, v in zip((4, 3, 2, 1, 0), thumb, strict=True)})
    return hand


def _default_open() -> dict[str, float]:
    return _hand((0.85, 0.05, 0.03), (-0.8, 1.3, 0.26, -0.52, -1.57))


def _default_via() -> dict[str, float]:
    return _hand((0.85, 0.95, 0.6), (-0.2, 1.2, 0.0, -0.25, -1.57))


def _default_closed() -> dict[str, float]:
    return _hand((1.575, 0.75, 0.3), (0.4, 0.9, 0.26, 0.1, -0.8))


def _default_squeeze() -> dict[str, float]:
    return _hand((1.6, 1.0, 0.6), (1.0, 0.5, 0.0, 0.0, 0.0))


class Phase(enum.Enum):
    """The expert's phases, in order; each lasts its ``ExpertConfig`` ``*_steps``."""

    APPROACH = "approach"  # arm to the pre-grasp pose above the grasp
    DESCEND = "descend"  # down to the grasp pose, hand open
    SETTLE = "settle"  # wait for the arm to arrive
    CLOSE = "close"  # thumb leads, fingers follow, along the open -> via -> closed path
    SQUEEZE = "squeeze"  # distal joints flex, thumb presses on
    LIFT = "lift"  # raise the grasp, cancelling the servos' sag under the load
    HOLD = "hold"  # keep the lifted grasp to the end of the episode


@dataclass(frozen=True)
class ExpertConfig:
    """Gains, offsets and timings of the scripted expert (one global setting, all objects).

    Attributes:
        approach_steps: env steps to reach the pre-grasp pose.
        descend_steps: env steps of the straight descent to the grasp pose.
        settle_steps: env steps to wait at the grasp pose (the servos lag their targets).
        close_steps: env steps over which the tips sweep closed.
        squeeze_steps: env steps over which the grip then tightens.
        lift_steps: env steps of the straight lift.
        pregrasp_height: height of the pre-grasp above the grasp pose (m).
        lift_height: how far the palm rises while lifting (m).
        grasp_across: palm-frame x (m) of the grasp centre: where the thumb opposes the
            first and middle fingers.
        finger_contact: palm-frame z (m) for the object's far face, where the closing
            fingertips have passed the bottom of their arc and push inwards and up.
        thumb_press: how far (m) inside the object's near face the closing thumb tip stops:
            the thumb leads, and the fingers press the object against it.
        thumb_squeeze: how much further (m) the thumb tip's target moves while squeezing.
        thumb_lead: fraction of the closing sweep by which the thumb leads the fingers (it
            reaches the object first; the fingers then press the object against it).
        thumb_grip: how far (0..1) the thumb's targets blend towards ``squeeze_hand``'s
            thumb entries while squeezing: past the object, so its servos press harder.
        tip_margin: least gap (m) between the open tips and the object.
        tip_clearance: height (m) of the lowest tip above the table at the grasp.
        clearance: least height (m) of the palm surface above the object's top under it.
        yaw_limits: hand yaws (rad, about the vertical, from rest) the arm reaches.
        yaw_candidates: hand yaws the planner tries, spread over ``yaw_limits``.
        rehearsals: how many of the best-ranked distinct grasps the expert may rehearse in a
            noise-free copy of the scene at the episode's start; it executes the first that
            lifts and holds the object (0: execute the best-ranked grasp untried).
        distinct_yaw: a candidate within this yaw (rad) of a better-ranked one ...
        distinct_centre: ... and within this distance (m) of its centre is dropped.
        elongation: principal-axis ratio above which a region counts as a handle.
        handle_weight: planner cost (m/rad) of a palm not lying across a handle.
        yaw_weight: planner cost (m/rad) of turning the hand from its rest yaw.
        centroid_weight: planner cost per metre from the region's centroid (stray contact
            points away from the region's bulk are poor grasp centres).
        payload_feedforward: fraction of the carried weight fed forward to the arm servos
            while lifting (they would sag under it, the wrist most).
        payload_filter: per-step smoothing of the carried weight (the part of the object's
            weight the table no longer supports).
        ik_damping: damping of the least-squares solve (m).
        ik_iterations: solver iterations per control step (more when planning).
        rotation_weights: weights of the orientation error about the palm's x, y, z axes
            (m/rad: how many metres of position error one radian is worth).
        open_hand: pre-shape joint targets (rad) by joint name.
        via_hand: halfway through the closing sweep (rad): keeps the thumb tip level.
        closed_hand: end of the closing sweep (rad): the fingertips past the object. The
            thumb follows the same open -> via -> closed path but stops at the object.
        squeeze_hand: final joint targets (rad): the fingers' distal joints flex too; the
            thumb's target moves ``thumb_squeeze`` on along its path and ``thumb_grip`` of
            the way to these thumb entries.
    """

    approach_steps: int = 35
    descend_steps: int = 25
    settle_steps: int = 8
    close_steps: int = 24
    squeeze_steps: int = 10
    lift_steps: int = 50
    pregrasp_height: float = 0.08
    lift_height: float = 0.08
    grasp_across: float = 0.025
    finger_contact: float = 0.09
    thumb_press: float = 0.03
    thumb_squeeze: float = 0.02
    thumb_lead: float = 0.4
    thumb_grip: float = 0.5
    tip_margin: float = 0.004
    tip_clearance: float = 0.002
    clearance: float = 0.01
    yaw_limits: tuple[float, float] = (-0.95, 0.6)
    yaw_candidates: int = 14
    rehearsals: int = 16
    distinct_yaw: float = 0.2
    distinct_centre: float = 0.02
    elongation: float = 1.6
    handle_weight: float = 0.03
    yaw_weight: float = 0.003
    centroid_weight: float = 0.5
    payload_feedforward: float = 1.0
    payload_filter: float = 0.3
    ik_damping: float = 0.02
    ik_iterations: int = 5
    rotation_weights: tuple[float, float, float] = (0.05, 0.2, 0.2)
    open_hand: dict[str, float] = field(default_factory=_default_open)
    via_hand: dict[str, float] = field(default_factory=_default_via)
    closed_hand: dict[str, float] = field(default_factory=_default_closed)
    squeeze_hand: dict[str, float] = field(default_factory=_default_squeeze)

    def __post_init__(self) -> None:
        if self.rehearsals < 0:
            raise ValueError(f"rehearsals must be >= 0, got {self.rehearsals}")

    def phase_at(self, step: int) -> Phase:
        """The phase of the grasp at ``step`` of the episode."""
        ends = (
            (Phase.APPROACH, self.approach_steps),
            (Phase.DESCEND, self.approach_steps + self.descend_steps),
            (Phase.SETTLE, self.close_start),
            (Phase.CLOSE, self.close_start + self.close_steps),
            (Phase.SQUEEZE, self.lift_start),
            (Phase.LIFT, self.lift_start + self.lift_steps),
        )
        return next((phase for phase, end in ends if step < end), Phase.HOLD)

    @property
    def close_start(self) -> int:
        """Step at which the tips start closing."""
        return self.approach_steps + self.descend_steps + self.settle_steps

    @property
    def lift_start(self) -> int:
        """Step at which the grip is complete and the lift starts."""
        return self.close_start + self.close_steps + self.squeeze_steps

    @property
    def hand_postures(self) -> tuple[dict[str, float], ...]:
        """Open, via, closed and squeeze postures, each over the same joints."""
        postures = (self.open_hand, self.via_hand, self.closed_hand, self.squeeze_hand)
        if any(set(p) != set(self.open_hand) for p in postures):
            raise ValueError("the hand postures must all name the same joints")
        return postures


@dataclass(frozen=True)
class HandGeometry:
    """Fingertip and thumb-tip sites of a hand posture, in the palm frame (m)."""

    tips: np.ndarray
    """(5, 3): first, middle, ring, little fingertips, thumb tip."""
    radii: np.ndarray
    """(5,): radii of the distal phalanges' capsules."""

    @classmethod
    def measure(cls, model: mujoco.MjModel, hand: dict[str, float]) -> HandGeometry:
        """Forward kinematics of the hand posture ``hand`` (joint name to angle)."""
        data = mujoco.MjData(model)
        for name, value in hand.items():
            data.qpos[model.jnt_qposadr[model.joint(name).id]] = value
        mujoco.mj_kinematics(model, data)
        palm = model.body(PALM_BODY).id
        rotation = data.xmat[palm].reshape(3, 3)
        sites = [model.site(name).id for name in TIP_SITES]
        tips = (data.site_xpos[sites] - data.xpos[palm]) @ rotation
        radii = []
        for body in TIP_BODIES:
            geoms = np.flatnonzero(
                (model.geom_bodyid == model.body(body).id) & (model.geom_contype > 0)
            )
            radii.append(float(model.geom_size[geoms, 0].max()))
        return cls(tips=tips, radii=np.asarray(radii))

    @property
    def lowest(self) -> float:
        """Palm-frame y of the lowest fingertip surface (negative: below the palm)."""
        return float((self.tips[:4, 1] - self.radii[:4]).min())

    @property
    def aperture(self) -> tuple[float, float]:
        """Palm-frame z of the thumb tip's and the nearest fingertip's inner surfaces."""
        thumb = self.tips[4, 2] + self.radii[4]
        fingers = float((self.tips[:4, 2] - self.radii[:4]).min())
        return float(thumb), fingers


@dataclass(frozen=True)
class GraspPlan:
    """Where and how to grasp, planned once per episode (world frame, metres, radians)."""

    centre: np.ndarray
    """Grasp centre on the affordance region."""
    yaw: float
    """Hand yaw about the vertical, relative to rest."""
    rotation: np.ndarray
    """Target world-from-palm rotation."""
    point: np.ndarray
    """Palm-frame point placed at ``grasp`` (level with the lowest open fingertip surface)."""
    thumb_stop: float
    """Palm-frame z where the closing thumb tip's inner surface stops (inside the near face)."""
    grasp: np.ndarray
    """Target world position of ``point`` at the grasp."""
    pregrasp: np.ndarray
    """Target world position of ``point`` before the descent."""
    feasible: bool
    """Whether the cross-section fits between the open tips and the tips descend clear."""


def _yaw_rotation(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _object_vertices(base: Any) -> np.ndarray:
    """World positions of (a subsample of) the object's visual-mesh vertices."""
    position, orientation = base.object_pose()
    vertices = np.asarray(base.asset.visual.vertices) * base.object_scale
    stride = max(1, len(vertices) // MAX_VERTICES)
    return vertices[::stride] @ orientation.T + position


def grasp_candidates(env: Any, config: ExpertConfig, hand: HandGeometry) -> list[GraspPlan]:
    """Distinct grasps to try, best first.

    Centres are the affordance points and their centroid, each tried at ``yaw_candidates``
    reachable yaws. A candidate is feasible when the object's cross-section between the
    thumb and the fingers (over the hand's width) fits between the open tips with
    ``tip_margin`` to spare, and no tip comes down on the object. Candidates are ranked by
    cost (feasible ones first): the horizontal distance to the object's centre of mass, plus
    ``centroid_weight`` times the distance to the region's centroid, ``handle_weight`` per
    radian the palm is off across an elongated region and ``yaw_weight`` per radian of yaw.
    A candidate within ``distinct_yaw`` and ``distinct_centre`` of a better one is dropped.
    """
    base = env.unwrapped
    points = base.affordance_points()
    centroid = points.mean(axis=0)
    world = _object_vertices(base)
    com = base.data.xipos[base.model.body(entities.OBJECT_BODY).id]
    preferred = _handle_yaw(points, config.elongation)
    centres = np.vstack([centroid, points])
    scored: list[tuple[float, float, np.ndarray, float, float, bool]] = []
    for yaw in np.linspace(*config.yaw_limits, config.yaw_candidates):
        rotation = _yaw_rotation(yaw) @ NEUTRAL_PALM
        for centre in centres:
            along, near, feasible = _fit_along(world, centre, rotation, hand, config)
            cost = float(np.linalg.norm(centre[:2] - com[:2])) + config.yaw_weight * abs(yaw)
            cost += config.centroid_weight * float(np.linalg.norm(centre[:2] - centroid[:2]))
            if preferred is not None:
                off = abs((yaw - preferred + np.pi / 2) % np.pi - np.pi / 2)
                cost += config.handle_weight * off
            cost += 0.0 if feasible else 1.0
            scored.append((cost, float(yaw), centre, along, near, feasible))
    scored.sort(key=lambda item: item[0])
    plans: list[GraspPlan] = []
    for _, yaw, centre, along, near, feasible in scored:
        if any(
            abs(plan.yaw - yaw) < config.distinct_yaw
            and np.linalg.norm(plan.centre - centre) < config.distinct_centre
            for plan in plans
        ):
            continue
        plans.append(_grasp_plan(world, centre, yaw, along, near, feasible, hand, config))
    return plans


def _grasp_plan(
    world: np.ndarray,
    centre: np.ndarray,
    yaw: float,
    along: float,
    near: float,
    feasible: bool,
    hand: HandGeometry,
    config: ExpertConfig,
) -> GraspPlan:
    """The grasp and pre-grasp poses of a chosen centre and yaw."""
    rotation = _yaw_rotation(yaw) @ NEUTRAL_PALM
    point = np.array([config.grasp_across, hand.lowest, along])
    # Height: the lowest tip skims the table, unless the palm must clear the object's top.
    local = (world - centre) @ rotation + point
    (x_lo, x_hi), (z_lo, z_hi) = PALM_FOOTPRINT
    under = (local[:, 0] > x_lo) & (local[:, 0] < x_hi) & (local[:, 2] > z_lo)
    under &= local[:, 2] < z_hi
    top = float(world[under, 2].max()) if under.any() else entities.TABLE_TOP_Z
    palm_above_point = -hand.lowest - PALM_HALF_THICKNESS
    height = max(
        entities.TABLE_TOP_Z + config.tip_clearance, top + config.clearance - palm_above_point
    )
    grasp = np.array([centre[0], centre[1], height])
    pregrasp = grasp + np.array([0.0, 0.0, config.pregrasp_height])
    return GraspPlan(
        centre.copy(), yaw, rotation, point, near + config.thumb_press, grasp, pregrasp, feasible
    )


def _handle_yaw(points: np.ndarray, elongation: float) -> float | None:
    """Hand yaw putting the palm's x axis along an elongated region's principal axis."""
    flat = points[:, :2] - points[:, :2].mean(axis=0)
    eigenvalues, eigenvectors = np.linalg.eigh(flat.T @ flat / len(flat))
    if eigenvalues[1] <= elongation**2 * max(eigenvalues[0], 1e-12):
        return None
    direction = eigenvectors[:, 1]
    # The palm's x axis is world -x at rest.
    return float(np.arctan2(-direction[1], -direction[0]))


def _fit_along(
    world: np.ndarray,
    centre: np.ndarray,
    rotation: np.ndarray,
    hand: HandGeometry,
    config: ExpertConfig,
) -> tuple[float, float, bool]:
    """Place the object's cross-section between the open tips, along the pinch (palm z).

    The far face goes to ``finger_contact`` (where the closing fingertips, past the bottom
    of their arc, push inwards and up), moved as needed so the object fits between the open
    tips. Returns the palm-frame z of the centre and of the near face, and whether the object
    fits with no tip coming down on it.
    """
    offsets = (world - centre) @ rotation  # palm-frame axes, origin at the centre
    across = offsets[:, 0] + config.grasp_across
    tips_x = hand.tips[:, 0]
    span = (across > tips_x.min() - hand.radii.max()) & (across < tips_x.max() + hand.radii.max())
    if not span.any():
        return config.finger_contact, config.finger_contact, True
    thumb_z, finger_z = hand.aperture
    near, far = offsets[span, 2].min(), offsets[span, 2].max()
    low = thumb_z + config.tip_margin - near
    high = finger_z - config.tip_margin - far
    if low > high:
        along = (low + high) / 2
        return along, along + near, False
    along = float(np.clip(config.finger_contact - far, low, high))
    # No tip may come down on the object: its column must be clear.
    for (tip_x, _, tip_z), radius in zip(hand.tips, hand.radii, strict=True):
        dx = across - tip_x
        dz = offsets[:, 2] + along - tip_z
        if np.any(dx * dx + dz * dz < (radius + config.tip_margin) ** 2):
            return along, along + near, False
    return along, along + near, True


class _ArmIK:
    """Damped least-squares inverse kinematics of a palm point on a scratch MjData."""

    def __init__(self, model: mujoco.MjModel, config: ExpertConfig) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        ids = np.array([model.joint(name).id for name in ARM_JOINTS])
        self.qpos_adr = model.jnt_qposadr[ids]
        self.dof_adr = model.jnt_dofadr[ids]
        # Stay clear of the joints' limit margins, where limit constraints push back.
        margin = 2.0 * model.jnt_margin[ids]
        self.low, self.high = model.jnt_range[ids].T + np.stack([margin, -margin])
        self.body = model.body(PALM_BODY).id
        self.damping = config.ik_damping
        self.weights = np.diag(config.rotation_weights)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def forward(self, qpos: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Palm position and rotation for arm joints ``q`` (other joints from ``qpos``)."""
        data = self.data
        data.qpos[:] = qpos
        data.qpos[self.qpos_adr] = q
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_comPos(self.model, data)
        return data.xpos[self.body].copy(), data.xmat[self.body].reshape(3, 3).copy()

    def solve(
        self,
        qpos: np.ndarray,
        q: np.ndarray,
        point: np.ndarray,
        target: np.ndarray,
        rotation: np.ndarray,
        iterations: int,
    ) -> np.ndarray:
        """Arm joints that put palm-frame ``point`` at ``target`` with palm ``rotation``.

        Starts from ``q`` and clips to the joint ranges at every iteration.
        """
        q = np.asarray(q, dtype=float).copy()
        quat, error_rot = np.zeros(4), np.zeros(3)
        for _ in range(iterations):
            position, current = self.forward(qpos, q)
            world_point = position + current @ point
            mujoco.mj_jac(self.model, self.data, self._jacp, self._jacr, world_point, self.body)
            mujoco.mju_mat2Quat(quat, (rotation @ current.T).ravel())
            mujoco.mju_quat2Vel(error_rot, quat, 1.0)
            # Orientation error and Jacobian in the palm frame, weighted per palm axis.
            to_palm = self.weights @ current.T
            jac = np.vstack([self._jacp[:, self.dof_adr], to_palm @ self._jacr[:, self.dof_adr]])
            error = np.concatenate([target - world_point, to_palm @ error_rot])
            gram = jac @ jac.T + self.damping**2 * np.eye(6)
            q = np.clip(q + jac.T @ np.linalg.solve(gram, error), self.low, self.high)
        return q


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _ramp(step: int, steps: int) -> float:
    """Smooth 0 -> 1 over ``steps`` steps from ``step`` = 0 (1 at the last one)."""
    return _smoothstep((step + 1) / steps)


class ScriptedExpert:
    """Approach, descend, close, squeeze and lift with privileged state (module docstring).

    Args:
        env: a ``graff/Grasp-v0`` env (wrapped or not).
        config: gains, offsets and timings; the defaults are tuned once for all objects.
    """

    def __init__(self, env: gym.Env, config: ExpertConfig | None = None) -> None:
        self.env = env
        self.config = config or ExpertConfig()
        self.plan: GraspPlan | None = None
        self.phase = Phase.APPROACH
        self._model: mujoco.MjModel | None = None
        self._ik: _ArmIK | None = None
        self._hand: HandGeometry | None = None
        self._rehearsal: tuple[mujoco.MjModel, Any, ScriptedExpert] | None = None
        self._step = 0

    def reset(self, plan: GraspPlan | None = None) -> None:
        """Plan a new episode: call after ``env.reset`` (``plan``: execute this grasp)."""
        base = cast("GraspEnv", self.env.unwrapped)
        if base.model is not self._model:
            self._bind(base.model)
        assert self._ik is not None and self._hand is not None
        self._episode_steps = task.episode_steps(self.env)
        if plan is None:
            candidates = grasp_candidates(self.env, self.config, self._hand)
            rehearsed = candidates[: self.config.rehearsals]
            plan = next((c for c in rehearsed if self._rehearse(c)), candidates[0])
        self._step = 0
        self.phase = Phase.APPROACH
        self.plan = plan
        qpos = base.data.qpos.copy()
        self._q_start = qpos[self._ik.qpos_adr].copy()
        self._q_pregrasp = self._ik.solve(
            qpos, self._q_start, plan.point, plan.pregrasp, plan.rotation, 100
        )
        self._q_cmd = self._q_start.copy()
        self._q_ik = self._q_pregrasp.copy()
        self._carried = 0.0
        self._ctrl_start = base.data.ctrl.copy()

    def _rehearse(self, plan: GraspPlan) -> bool:
        """Whether ``plan``, executed in a noise-free copy of the current scene, succeeds."""
        base = cast("GraspEnv", self.env.unwrapped)
        if self._rehearsal is None or self._rehearsal[0] is not base.model:
            scene = self._rehearsal_env(base)
            self._rehearsal = (base.model, scene, ScriptedExpert(scene, self.config))
        _, scene, actor = self._rehearsal
        scene.reset()
        kind = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(base.model, kind))
        mujoco.mj_getState(base.model, base.data, state, kind)
        mujoco.mj_setState(scene.model, scene.data, state, kind)
        mujoco.mj_forward(scene.model, scene.data)
        actor.reset(plan)
        # The evaluation's criterion: held for the last HOLD_STEPS steps.
        steps = self._episode_steps
        for t in range(steps):
            _, _, terminated, truncated, info = scene.step(actor.act())
            if terminated or truncated or (t >= steps - task.HOLD_STEPS and not info["held"]):
                return False
        return True

    @staticmethod
    def _rehearsal_env(base: Any) -> Any:
        """The env's own configuration and object, without noise, on state observations."""
        from graff.sim.grasp_env import GraspEnv

        options = {f.name: getattr(base.config, f.name) for f in fields(base.config)}
        options.update(
            object=base.asset, obs=("proprio",), prior="none", noise=None,
            affordance_source="ground_truth", affordance_checkpoint=None,
        )  # fmt: skip
        return GraspEnv(**options)

    def _bind(self, model: mujoco.MjModel) -> None:
        """Per-model set-up: solver, actuator indices, hand postures and their geometry."""
        cfg = self.config
        self._model = model
        self._ik = _ArmIK(model, cfg)
        joint_of_actuator = model.actuator_trnid[:, 0]
        arm = [model.joint(name).id for name in ARM_JOINTS]
        self._arm_actuators = np.array(
            [int(np.flatnonzero(joint_of_actuator == j)[0]) for j in arm]
        )
        self._arm_gains = model.actuator_gainprm[self._arm_actuators, 0].copy()
        self._table_body = int(model.geom_bodyid[model.geom("table_top").id])
        self._hand_actuators = np.setdiff1d(np.arange(model.nu), self._arm_actuators)
        names = [model.joint(int(joint_of_actuator[a])).name for a in self._hand_actuators]
        self._thumb = np.array([name.startswith("TH") for name in names])
        self._postures = np.array(
            [[posture[name] for name in names] for posture in cfg.hand_postures]
        )
        self._hand = HandGeometry.measure(model, cfg.open_hand)
        # Along the open -> via -> closed path: the lowest fingertip (the palm rises and falls
        # with the fingers' arc so they sweep level; the thumb's path is level by design) and
        # the thumb tip's inner surface (to stop it at the object).
        path = np.linspace(0.0, 1.5, 31)
        geometry = [
            HandGeometry.measure(model, dict(zip(names, self._path(u), strict=True))) for u in path
        ]
        lowest = [g.lowest for g in geometry]
        self._finger_depth = (path[:21], np.asarray(lowest[:21]))
        self._thumb_reach = (np.asarray([g.aperture[0] for g in geometry]), path)

    def _payload(self) -> np.ndarray:
        """Arm target offsets that cancel the servos' sag under the held object's weight.

        The weight at the object's centre of mass, carried by the palm, loads the arm joints
        with ``J^T m g``; a position servo settles ``torque / kp`` short of its target.
        """
        assert self._ik is not None
        base = cast("GraspEnv", self.env.unwrapped)
        model, ik = base.model, self._ik
        body = model.body(entities.OBJECT_BODY).id
        ik.forward(base.data.qpos, self._q_ik)
        jacp = np.zeros((3, model.nv))
        mujoco.mj_jac(model, ik.data, jacp, None, base.data.xipos[body], ik.body)
        weight = -model.body_subtreemass[body] * model.opt.gravity
        return (jacp[:, ik.dof_adr].T @ weight) / self._arm_gains

    def _carried_fraction(self) -> float:
        """Fraction of the object's weight the hand carries: what the table no longer does."""
        base = cast("GraspEnv", self.env.unwrapped)
        model, data = base.model, base.data
        body = model.body(entities.OBJECT_BODY).id
        bodies = model.geom_bodyid
        force = np.zeros(6)
        support = 0.0
        for i in range(data.ncon):
            contact = data.contact[i]
            pair = {int(bodies[contact.geom[0]]), int(bodies[contact.geom[1]])}
            if pair == {body, self._table_body}:
                mujoco.mj_contactForce(model, data, i, force)
                support += abs(force[0] * contact.frame[2])
        weight = -model.body_subtreemass[body] * model.opt.gravity[2]
        return float(np.clip(1.0 - support / weight, 0.0, 1.0))

    def _path(self, u: float) -> np.ndarray:
        """Hand joint targets at ``u`` along open (0) -> via (0.5) -> closed (1), and beyond."""
        open_, via, closed, _ = self._postures
        if u <= 0.5:
            return open_ + 2.0 * u * (via - open_)
        return via + (2.0 * u - 1.0) * (closed - via)

    def _thumb_progress(self, reach: float) -> float:
        """Path position at which the thumb tip's inner surface reaches palm-frame z ``reach``."""
        reaches, path = self._thumb_reach
        return float(np.interp(reach, reaches, path))

    def act(self, obs: Any = None) -> np.ndarray:
        """The next action in [-1, 1] (``obs`` is unused: the expert reads the true state)."""
        if self.plan is None or self._ik is None:
            raise RuntimeError("call reset() after env.reset() before act()")
        cfg, plan = self.config, self.plan
        base = cast("GraspEnv", self.env.unwrapped)
        t = self._step
        self._step += 1
        self.phase = cfg.phase_at(t)
        progress = min(max((t - cfg.close_start + 1) / cfg.close_steps, 0.0), 1.0)
        squeezing = _ramp(t - cfg.close_start - cfg.close_steps, cfg.squeeze_steps)
        lead = cfg.thumb_lead
        fingers = _smoothstep((progress - lead) / (1 - lead))
        thumb = _smoothstep(progress / (1 - lead)) * self._thumb_progress(plan.thumb_stop)
        thumb += squeezing * (
            self._thumb_progress(plan.thumb_stop + cfg.thumb_squeeze)
            - self._thumb_progress(plan.thumb_stop)
        )
        if self.phase is Phase.APPROACH:
            s = _ramp(t, cfg.approach_steps)
            self._q_cmd = (1 - s) * self._q_start + s * self._q_pregrasp
        else:
            s = _ramp(t - cfg.approach_steps, cfg.descend_steps)
            target = (1 - s) * plan.pregrasp + s * plan.grasp
            target[2] += cfg.lift_height * _ramp(t - cfg.lift_start, cfg.lift_steps)
            point = plan.point.copy()
            point[1] = np.interp(fingers, *self._finger_depth)
            self._q_ik = self._ik.solve(
                base.data.qpos, self._q_ik, point, target, plan.rotation, cfg.ik_iterations
            )
            if t >= cfg.lift_start:
                carried = self._carried_fraction()
                self._carried += cfg.payload_filter * (carried - self._carried)
            self._q_cmd = self._q_ik + self._carried * cfg.payload_feedforward * self._payload()
        finger_targets = (1 - squeezing) * self._path(fingers) + squeezing * self._postures[3]
        grip = squeezing * cfg.thumb_grip
        thumb_targets = (1 - grip) * self._path(thumb) + grip * self._postures[3]
        hand = np.where(self._thumb, thumb_targets, finger_targets)
        ctrl = self._ctrl_start.copy()
        ctrl[self._arm_actuators] = self._q_cmd
        ctrl[self._hand_actuators] = hand
        return base.action_for_ctrl(ctrl)
