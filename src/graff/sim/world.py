"""One compiled grasping scene per object, with its cached ids, renderers and contact rules.

:func:`build_world` compiles the scene the entities compose (:mod:`graff.sim.entities`) and
caches what every step reads: the object's body and joint, the hand-point sites, the
egocentric camera, and each geom's kind (thumb, other finger, rest of the hand, object,
table), from which :meth:`World.contacts` counts the contacts the held rule needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from graff.objects.asset import ObjectAsset
from graff.sim import entities
from graff.sim.camera import RGBDRenderer, make_renderer
from graff.sim.config import EnvConfig

VIDEO_SIZE = (480, 480)
"""Height and width of the third-person video frames."""
THUMB, FINGER, HAND, OBJECT, TABLE = 1, 2, 4, 8, 16
"""Geom kinds, one bit each: thumb, other fingers' phalanges, rest of the hand and arm,
the object, the table top."""
HAND_ANY = THUMB | FINGER | HAND
UNSTABLE_WARNINGS = np.array(
    [
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADQVEL,
    ],
    dtype=int,
)
"""MuJoCo's warnings that mean the simulation has become unstable."""
THUMB_BODIES = ("thproximal", "thhub", "thmiddle", "thdistal")
FINGER_BODIES = tuple(
    f"{finger}{phalanx}"
    for finger in ("ff", "mf", "rf", "lf")
    for phalanx in ("proximal", "middle", "distal")
)


@dataclass(frozen=True)
class ContactCounts:
    """Contacts of the object in one state, by what touches it."""

    hand: int
    """Any part of the hand or arm (the table excluded)."""
    thumb: int
    finger: int
    """The other fingers' phalanges."""
    table: int


@dataclass
class World:
    """One compiled scene (per object), with cached ids and lazily created renderers."""

    asset: ObjectAsset
    model: mujoco.MjModel
    data: mujoco.MjData
    object_body: int
    object_qpos: int
    hand_point_sites: np.ndarray
    geom_kind: np.ndarray
    """Per geom: THUMB, FINGER, HAND, OBJECT, TABLE or 0."""
    ego_camera: int
    object_piece: np.ndarray
    """Per geom: the index of the object's collision piece it is, or -1."""
    base_mass: float
    """The object's compiled mass (kg) and inertia, before any mass scaling."""
    base_inertia: np.ndarray
    mass_scale: float = 1.0
    ego_renderer: RGBDRenderer | None = None
    video_renderer: mujoco.Renderer | None = None

    def contacts(self) -> ContactCounts:
        """Count the object's current contacts with the hand, thumb, fingers and table."""
        pair = self._contact_kinds()
        touches_object = (pair & OBJECT).astype(bool) & ~(pair & TABLE).astype(bool)
        return ContactCounts(
            hand=int(np.count_nonzero(touches_object & (pair & HAND_ANY).astype(bool))),
            thumb=int(np.count_nonzero(pair == THUMB | OBJECT)),
            finger=int(np.count_nonzero(pair == FINGER | OBJECT)),
            table=int(np.count_nonzero(pair == OBJECT | TABLE)),
        )

    def hand_contact_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """The hand's contacts with the object now: the object's collision piece each one
        touches (k,; indices into ``asset.pieces``) and its normal force (k,) in newtons."""
        geoms = self.data.contact.geom
        pair = self._contact_kinds()
        mask = (pair & OBJECT).astype(bool) & (pair & HAND_ANY).astype(bool)
        mask &= ~(pair & TABLE).astype(bool)
        indices = np.flatnonzero(mask)
        wrench = np.zeros(6)
        forces = np.empty(len(indices))
        for k, index in enumerate(indices):
            mujoco.mj_contactForce(self.model, self.data, int(index), wrench)
            forces[k] = abs(wrench[0])  # the normal component, in the contact frame
        pieces = np.maximum(
            self.object_piece[geoms[indices, 0]], self.object_piece[geoms[indices, 1]]
        )
        return pieces, forces

    def _contact_kinds(self) -> np.ndarray:
        """Per current contact: the kinds of its two geoms, one bit each, OR-ed."""
        pair = self.geom_kind[self.data.contact.geom]
        return pair[:, 0] | pair[:, 1]

    def set_mass_scale(self, scale: float) -> None:
        """Scale the object's mass and inertia to ``scale`` x the compiled ones."""
        if self.mass_scale == scale:
            return
        self.model.body_mass[self.object_body] = self.base_mass * scale
        self.model.body_inertia[self.object_body] = self.base_inertia * scale
        mujoco.mj_setConst(self.model, self.data)  # the solver's mass-dependent constants
        self.mass_scale = scale

    def place_at_start(self, yaw: float, margin_fraction: float) -> None:
        """The task's standard start: the model's home pose moved inside the joint limits
        (:meth:`move_inside_limits`), the object upright on the table at ``yaw`` degrees."""
        mujoco.mj_resetData(self.model, self.data)
        self.move_inside_limits(margin_fraction)
        adr, half = self.object_qpos, np.deg2rad(yaw) / 2
        self.data.qpos[adr : adr + 3] = [0.0, 0.0, entities.TABLE_TOP_Z]
        self.data.qpos[adr + 3 : adr + 7] = [np.cos(half), 0.0, 0.0, np.sin(half)]

    def move_inside_limits(self, margin_fraction: float) -> None:
        """Move every actuated joint clear of its limits' margins by ``margin_fraction`` of
        its range: at the model's home pose several joints sit at a limit, whose constraint
        would push them out and make the pose drift under a held target."""
        model, data = self.model, self.data
        joints = model.actuator_trnid[:, 0]
        limited = model.jnt_limited[joints].astype(bool)
        low, high = model.jnt_range[joints].T
        margin = model.jnt_margin[joints] + margin_fraction * (high - low)
        adr = model.jnt_qposadr[joints]
        q = data.qpos[adr]
        data.qpos[adr] = np.where(limited, np.clip(q, low + margin, high - margin), q)

    def ego_rgbd(self, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
        """Egocentric RGB (H, W, 3) and metric depth (H, W) of the current state."""
        if self.ego_renderer is None:
            self.ego_renderer = RGBDRenderer(self.model, height, width)
        self.ego_renderer.update_scene(self.data, camera=self.ego_camera)
        return self.ego_renderer.render_rgbd()

    def video_frame(self, camera: int | str | mujoco.MjvCamera) -> np.ndarray:
        """A third-person RGB frame (:data:`VIDEO_SIZE`) from ``camera``."""
        if self.video_renderer is None:
            self.video_renderer = make_renderer(self.model, *VIDEO_SIZE)
        self.video_renderer.update_scene(self.data, camera=camera)
        return self.video_renderer.render()

    def close(self) -> None:
        for renderer in (self.ego_renderer, self.video_renderer):
            if renderer is not None:
                renderer.close()
        self.ego_renderer = self.video_renderer = None


class InstabilityMonitor:
    """Notices a simulation gone unstable: a new bad-acceleration/position/velocity warning
    since the last look, or a non-finite state; counts the episodes it ended."""

    def __init__(self) -> None:
        self.seen = 0
        self.count = 0
        """Unstable transitions so far (the env's ``unstable_count``)."""

    def rearm(self, data: mujoco.MjData) -> None:
        """Forget the warnings ``data`` holds now (after a reset)."""
        self.seen = _warning_count(data)

    def check(self, data: mujoco.MjData) -> bool:
        """True when ``data`` has become unstable since the last check."""
        count = _warning_count(data)
        bad = count > self.seen
        self.seen = count
        return bad or not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all())


def _warning_count(data: mujoco.MjData) -> int:
    return int(data.warning.number[UNSTABLE_WARNINGS].sum())


def build_world(asset: ObjectAsset, config: EnvConfig) -> World:
    """Compile the grasping scene for ``asset`` under ``config`` and cache its ids."""
    height, width = config.image_size
    render = entities.RenderSettings(
        width=max(width, VIDEO_SIZE[1]), height=max(height, VIDEO_SIZE[0]), fast=config.fast_render
    )
    spec = entities.build_grasp_spec(
        asset,
        mass=config.mass or asset.mass,
        scale=config.scale or asset.scale,
        render=render,
        physics=config.physics,
    )
    spec.option.timestep = config.timestep
    model = spec.compile()
    body_of_geom = model.geom_bodyid
    hand_bodies = np.flatnonzero(subtree_mask(model, model.body(entities.HAND_ROOT_BODY).id))
    object_body = model.body(entities.OBJECT_BODY).id
    geom_kind = np.zeros(model.ngeom, dtype=np.int8)
    geom_kind[np.isin(body_of_geom, hand_bodies)] = HAND
    geom_kind[np.isin(body_of_geom, [model.body(name).id for name in THUMB_BODIES])] = THUMB
    geom_kind[np.isin(body_of_geom, [model.body(name).id for name in FINGER_BODIES])] = FINGER
    geom_kind[body_of_geom == object_body] = OBJECT
    geom_kind[model.geom("table_top").id] = TABLE
    return World(
        asset=asset,
        model=model,
        data=mujoco.MjData(model),
        object_body=object_body,
        object_qpos=int(model.jnt_qposadr[model.joint(entities.OBJECT_JOINT).id]),
        hand_point_sites=np.array([model.site(s).id for s in entities.HAND_POINT_SITES]),
        geom_kind=geom_kind,
        ego_camera=model.camera(entities.EGO_CAMERA).id,
        object_piece=_piece_indices(model),
        base_mass=float(model.body_mass[object_body]),
        base_inertia=model.body_inertia[object_body].copy(),
    )


def _piece_indices(model: mujoco.MjModel) -> np.ndarray:
    names = [model.geom(g).name for g in range(model.ngeom)]
    return np.array(
        [
            int(n[len(entities.OBJECT_PIECE_GEOM) :])
            if n.startswith(entities.OBJECT_PIECE_GEOM)
            else -1
            for n in names
        ]
    )


def subtree_mask(model: mujoco.MjModel, root: int) -> np.ndarray:
    """Bool per body: True for ``root`` and its descendants."""
    mask = np.zeros(model.nbody, dtype=bool)
    mask[root] = True
    for body in range(root + 1, model.nbody):
        mask[body] = mask[model.body_parentid[body]]
    return mask
