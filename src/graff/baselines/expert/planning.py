"""Where to grasp: hand geometry in the palm frame and the ranked grasp candidates."""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import trimesh

from graff.baselines.expert.config import (
    MAX_VERTICES,
    NEUTRAL_PALM,
    PALM_BODY,
    PALM_FOOTPRINT,
    PALM_HALF_THICKNESS,
    PLAN_EDGE,
    TIP_BODIES,
    TIP_SITES,
    ExpertConfig,
)
from graff.sim import entities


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
    roll: float
    """Palm roll about the fingers' axis (0: palm down; the approach is along the palm normal)."""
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


def _rotation_about_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def palm_rotation(yaw: float, roll: float = 0.0) -> np.ndarray:
    """World-from-palm rotation: the rest palm rolled about its z axis, then yawed."""
    return _rotation_about_z(yaw) @ NEUTRAL_PALM @ _rotation_about_z(roll)


_PLANNING_VERTICES: weakref.WeakKeyDictionary[trimesh.Trimesh, dict[float, np.ndarray]] = (
    weakref.WeakKeyDictionary()
)


def planning_vertices(mesh: trimesh.Trimesh, scale: float) -> np.ndarray:
    """Object-frame points (simulated scale) the planner sees: the mesh's vertices, after
    splitting any edge longer than :data:`PLAN_EDGE` (a coarse mesh, such as an 8-vertex
    box, would otherwise show the planner its corners only), then an even subsample of at
    most :data:`MAX_VERTICES`. Computed once per mesh and scale (read-only)."""
    cached = _PLANNING_VERTICES.setdefault(mesh, {})
    if scale not in cached:
        if mesh.edges_unique_length.max() * scale > PLAN_EDGE:
            vertices, _ = trimesh.remesh.subdivide_to_size(
                mesh.vertices, mesh.faces, PLAN_EDGE / scale, max_iter=20
            )
        else:
            vertices = mesh.vertices
        vertices = np.asarray(vertices) * scale
        points = vertices[:: max(1, len(vertices) // MAX_VERTICES)].copy()
        points.setflags(write=False)
        cached[scale] = points
    return cached[scale]


def object_vertices(base: Any) -> np.ndarray:
    """World positions of the :func:`planning_vertices` of the object."""
    position, orientation = base.object_pose()
    return planning_vertices(base.asset.visual, base.object_scale) @ orientation.T + position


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
    world = object_vertices(base)
    com = base.data.xipos[base.model.body(entities.OBJECT_BODY).id]
    preferred = _handle_yaw(points, config.elongation)
    centres = np.vstack([centroid, points])
    scored: list[tuple[float, float, float, np.ndarray, float, float, bool]] = []
    for roll in config.palm_rolls:
        for yaw in np.linspace(*config.yaw_limits, config.yaw_candidates):
            rotation = palm_rotation(yaw, roll)
            for centre in centres:
                along, near, feasible = _fit_along(world, centre, rotation, hand, config)
                cost = float(np.linalg.norm(centre[:2] - com[:2])) + config.yaw_weight * abs(yaw)
                cost += config.centroid_weight * float(np.linalg.norm(centre[:2] - centroid[:2]))
                if preferred is not None:
                    off = abs((yaw - preferred + np.pi / 2) % np.pi - np.pi / 2)
                    cost += config.handle_weight * off
                cost += 0.0 if feasible else 1.0
                cost += config.roll_weight * abs(roll)
                scored.append((cost, float(yaw), float(roll), centre, along, near, feasible))
    scored.sort(key=lambda item: item[0])
    plans: list[GraspPlan] = []
    for _, yaw, roll, centre, along, near, feasible in scored:
        if any(
            abs(plan.yaw - yaw) < config.distinct_yaw
            and plan.roll == roll
            and np.linalg.norm(plan.centre - centre) < config.distinct_centre
            for plan in plans
        ):
            continue
        plan = _grasp_plan(world, centre, yaw, roll, along, near, feasible, hand, config)
        if plan is not None:
            plans.append(plan)
    return plans


def _grasp_plan(
    world: np.ndarray,
    centre: np.ndarray,
    yaw: float,
    roll: float,
    along: float,
    near: float,
    feasible: bool,
    hand: HandGeometry,
    config: ExpertConfig,
) -> GraspPlan | None:
    """The grasp and pre-grasp poses of a chosen centre, yaw and roll (``None``: the palm
    would face upwards).

    The grasp lies on the line through ``centre`` along the palm normal: as close as the
    fingertips' clearance over the table allows, unless the palm must stand off the object
    (palm down: the lowest tip skims the table, or the palm clears the object's top)."""
    rotation = palm_rotation(yaw, roll)
    normal = rotation[:, 1]  # out of the back of the hand: world up when palm down
    if normal[2] <= 1e-6:
        return None
    point = np.array([config.grasp_across, hand.lowest, along])
    local = (world - centre) @ rotation + point
    (x_lo, x_hi), (z_lo, z_hi) = PALM_FOOTPRINT
    under = (local[:, 0] > x_lo) & (local[:, 0] < x_hi) & (local[:, 2] > z_lo)
    under &= local[:, 2] < z_hi
    # How far the object reaches towards the palm under its footprint, along the normal.
    reach = float(((world[under] - centre) @ normal).max()) if under.any() else -np.inf
    palm_above_point = -hand.lowest - PALM_HALF_THICKNESS
    # The fingertips' surfaces, relative to ``point``, in world z.
    tips_z = (hand.tips[:4] - point) @ rotation.T[:, 2] - hand.radii[:4]
    table = entities.TABLE_TOP_Z + config.tip_clearance - float(tips_z.min()) - centre[2]
    offset = max(table / normal[2], reach + config.clearance - palm_above_point)
    grasp = centre + offset * normal
    pregrasp = grasp + config.pregrasp_height * normal
    return GraspPlan(
        centre.copy(), yaw, roll, rotation, point, near + config.thumb_press, grasp, pregrasp,
        feasible,
    )  # fmt: skip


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
    if not span.any():  # nothing between the fingers: closing would grasp air
        return config.finger_contact, config.finger_contact, False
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
