"""The expert's settings: joint and site names, hand postures, phases, :class:`ExpertConfig`."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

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
PLAN_EDGE = 0.01
"""Longest mesh edge (m) the planner accepts as is; longer edges are split first."""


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
        rolls: palm rolls (rad, about the fingers' axis; negative lowers the thumb's side
            and raises the little finger's) the planner tries besides palm down (0); a
            rolled grasp approaches along the palm normal. ``(0,)``: palm down only.
        roll_weight: planner cost (m/rad) of rolling the palm.
        rehearsals: how many of the best-ranked distinct grasps the expert may rehearse in a
            noise-free copy of the scene at the episode's start, palm down first, then as
            many of each roll in ``rolls``; it executes the first that lifts and holds the
            object (0: execute the best-ranked grasp untried).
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
    rolls: tuple[float, ...] = (-0.35, -0.6)
    roll_weight: float = 0.05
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
    def palm_rolls(self) -> tuple[float, ...]:
        """Palm down (0), then each distinct roll of ``rolls``: the order grasps are tried in."""
        return tuple(dict.fromkeys((0.0, *self.rolls)))

    @property
    def hand_postures(self) -> tuple[dict[str, float], ...]:
        """Open, via, closed and squeeze postures, each over the same joints."""
        postures = (self.open_hand, self.via_hand, self.closed_hand, self.squeeze_hand)
        if any(set(p) != set(self.open_hand) for p in postures):
            raise ValueError("the hand postures must all name the same joints")
        return postures
