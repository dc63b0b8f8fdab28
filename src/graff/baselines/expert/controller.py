"""The phase controller: :class:`ScriptedExpert` plans, rehearses and executes a grasp."""

from __future__ import annotations

import logging
from dataclasses import fields
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import mujoco
import numpy as np

from graff.baselines.expert.config import ARM_JOINTS, ExpertConfig, Phase
from graff.baselines.expert.ik import _ArmIK
from graff.baselines.expert.planning import (
    GraspPlan,
    HandGeometry,
    grasp_candidates,
    object_vertices,
)
from graff.sim import entities, task
from graff.sim.rollout import rollout

if TYPE_CHECKING:
    from graff.sim.grasp_env import GraspEnv


logger = logging.getLogger(__name__)

PLAN_STATUSES = {
    "rehearsed": "a rehearsed grasp held",
    "unrehearsed": "rehearsals are off",
    "none_held": "no rehearsed grasp held",
    "infeasible": "no candidate grasp fits the object between the open fingers",
}
"""How the expert chose an episode's grasp (:attr:`ScriptedExpert.plan_status`)."""


def plan_status(candidates: list[GraspPlan], rehearsed: GraspPlan | None, rehearsals: int) -> str:
    """The key of :data:`PLAN_STATUSES` for a planned episode."""
    if rehearsed is not None:
        return "rehearsed"
    if not any(c.feasible for c in candidates):
        return "infeasible"
    return "unrehearsed" if rehearsals == 0 else "none_held"


APPROACH_CHECKS = 12
"""Poses along the straight approach checked for an open fingertip sweeping into the object."""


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
        self._q_via: np.ndarray | None = None
        self.plan_status: str | None = None
        """How this episode's grasp was chosen (:data:`PLAN_STATUSES`; None: given to reset)."""

    def reset(self, plan: GraspPlan | None = None) -> None:
        """Plan a new episode: call after ``env.reset`` (``plan``: execute this grasp)."""
        base = cast("GraspEnv", self.env.unwrapped)
        if base.model is not self._model:
            self._bind(base.model)
        assert self._ik is not None and self._hand is not None
        self._episode_steps = task.episode_steps(self.env)
        self.plan_status = None
        if plan is None:
            candidates = grasp_candidates(self.env, self.config, self._hand)
            if not candidates:
                raise RuntimeError(
                    f"the expert found no grasp candidate for {base.asset.name!r} "
                    "(every palm pose would face upwards)"
                )
            rehearsed = next(
                (c for c in self._rehearsal_order(candidates) if self._rehearse(c)), None
            )
            plan = rehearsed or candidates[0]
            self.plan_status = plan_status(candidates, rehearsed, self.config.rehearsals)
            if self.plan_status != "rehearsed":
                logger.info(
                    "expert on %s: %s; executing the best-ranked grasp",
                    base.asset.name, PLAN_STATUSES[self.plan_status],
                )  # fmt: skip
        self._step = 0
        self.phase = Phase.APPROACH
        self.plan = plan
        qpos = base.data.qpos.copy()
        self._q_start = qpos[self._ik.qpos_adr].copy()
        self._q_pregrasp = self._ik.solve(
            qpos, self._q_start, plan.point, plan.pregrasp, plan.rotation, 100
        )
        self._q_via = self._rise_over(base, plan, qpos)
        self._q_cmd = self._q_start.copy()
        self._q_ik = self._q_pregrasp.copy()
        self._carried = 0.0
        self._ctrl_start = base.data.ctrl.copy()

    def _rise_over(self, base: GraspEnv, plan: GraspPlan, qpos: np.ndarray) -> np.ndarray | None:
        """Arm joints of a via pose straight above the start, high enough for the open
        fingertips to clear the object's top by ``clearance`` (and at least as high as the
        pre-grasp), when the straight approach would sweep an open fingertip into the object
        (over a tall object); None when it would not. The approach then passes through it."""
        assert self._ik is not None and self._hand is not None
        hand, clearance = self._hand, self.config.clearance
        world = object_vertices(base)
        palm, rotation = self._ik.forward(qpos, self._q_start)
        for s in np.linspace(0.0, 1.0, APPROACH_CHECKS):
            at, turned = self._ik.forward(qpos, (1 - s) * self._q_start + s * self._q_pregrasp)
            tips = at + hand.tips[:4] @ turned.T
            gaps = np.linalg.norm(world[None] - tips[:, None], axis=2) - hand.radii[:4, None]
            if gaps.min() < clearance:
                break
        else:
            return None
        tips = palm + hand.tips[:4] @ rotation.T
        lowest_tip = float((tips[:, 2] - hand.radii[:4]).min())
        start = palm + rotation @ plan.point
        via = start.copy()
        via[2] = max(start[2] + world[:, 2].max() + clearance - lowest_tip, plan.pregrasp[2])
        return self._ik.solve(qpos, self._q_start, plan.point, via, rotation, 100)

    def _rehearsal_order(self, candidates: list[GraspPlan]) -> list[GraspPlan]:
        """The best ``rehearsals`` palm-down candidates, then the best of each roll in turn."""
        cfg = self.config
        order: list[GraspPlan] = []
        for roll in cfg.palm_rolls:
            order += [c for c in candidates if c.roll == roll][: cfg.rehearsals]
        return order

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
        # The evaluation's criterion: held for the last HOLD_STEPS steps; stop at the first
        # step of those that is not held.
        steps = self._episode_steps
        log = rollout(
            scene,
            actor,
            reset=False,
            max_steps=steps,
            stop=lambda log: log.length > steps - task.HOLD_STEPS and not log.held[-1],
        ).log
        return log.length == steps and log.success()

    @staticmethod
    def _rehearsal_env(base: Any) -> Any:
        """The env's own configuration and object, without noise, on state observations."""
        from graff.sim.grasp_env import GraspEnv

        options = {f.name: getattr(base.config, f.name) for f in fields(base.config)}
        options.update(
            object=base.asset, obs=("proprio",), prior="none", noise=None,
            # its points feed no reward (prior none): any source that needs no predictor
            affordance_source="ground_truth" if base.asset.has_contact_map else "surface",
            affordance_checkpoint=None,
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
            if self._q_via is None:
                s = _ramp(t, cfg.approach_steps)
                self._q_cmd = (1 - s) * self._q_start + s * self._q_pregrasp
            else:  # up first, then over: each leg half the approach
                half = cfg.approach_steps // 2
                if t < half:
                    s = _ramp(t, half)
                    self._q_cmd = (1 - s) * self._q_start + s * self._q_via
                else:
                    s = _ramp(t - half, cfg.approach_steps - half)
                    self._q_cmd = (1 - s) * self._q_via + s * self._q_pregrasp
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
