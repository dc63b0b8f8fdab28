"""Rendering one Stage I sample: an object's scene, a perturbed egocentric view, its mask.

Each sample places one object instance on the table at a random yaw (by default from the
object's own start-yaw range, as the grasping task places it), perturbs the
egocentric camera (position and look-at point jittered by a few cm), sometimes poses the hand
at random (it may then occlude the object) and recolours the object, renders the scene at
high resolution and crops it around the object (see :mod:`graff.affordance.view`).
The mask is the set of pixels whose visible surface is the ``object_affordance`` geom in a
segmentation render, so it is occlusion-correct by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from graff.affordance.config import AROUND_ELEVATION_DEG, IMAGE_SIZE, VIEW_SETS
from graff.affordance.view import CROP_MARGIN, ObjectView, bounding_sphere, render_object_view
from graff.objects.asset import ObjectAsset
from graff.sim import entities
from graff.sim.camera import RGBDRenderer
from graff.sim.config import check_choice, reset_yaw_range

VIEW_CAMERA = "affordance_view"
"""The movable camera added to each scene for the perturbed egocentric views."""
_OBJECT_GEOMS = (entities.OBJECT_VISUAL_GEOM, entities.AFFORDANCE_GEOM)
_ARM_SLIDES = {"ARTz": (0.0, 0.35)}
"""Raised-hand range of the arm's vertical slide (m); other joints use their full range."""


@dataclass(frozen=True)
class RenderConfig:
    """How samples are rendered (all recorded in the manifest).

    Attributes:
        image_size: side of the square crops written to disk (pixels).
        render_size: side of the full egocentric render the crop is cut from.
        crop_margin: crop half-width over the projected bounding-sphere radius.
        yaw_range_deg: object yaw (degrees), uniform; None: each object's own start-yaw
            range, the poses the grasping task starts it in (``ObjectAsset.yaw_range_deg``).
        position_jitter_m: egocentric camera position offset, uniform per axis.
        look_jitter_m: offset of the point the camera looks at, uniform per axis.
        hand_pose_probability: chance of a random hand pose (raised arm, random fingers).
        recolour_probability: chance of a random object colour instead of its own.
        views: ``"egocentric"`` (the task's camera, jittered) or ``"around"`` (a camera at
            any azimuth, an elevation in :data:`AROUND_ELEVATION_DEG` and the egocentric
            camera's distance +-10 %, looking at the object's centre, with the same jitter).
    """

    image_size: int = IMAGE_SIZE
    render_size: int = 480
    crop_margin: float = CROP_MARGIN
    yaw_range_deg: tuple[float, float] | None = None
    position_jitter_m: float = 0.04
    look_jitter_m: float = 0.03
    hand_pose_probability: float = 0.3
    recolour_probability: float = 0.5
    views: str = "egocentric"

    def __post_init__(self) -> None:
        check_choice("views", self.views, VIEW_SETS, ValueError)
        if self.yaw_range_deg is not None:
            object.__setattr__(self, "yaw_range_deg", tuple(self.yaw_range_deg))
        if self.image_size < 8 or self.render_size < self.image_size:
            raise ValueError(
                f"need 8 <= image_size <= render_size, got {self.image_size}, {self.render_size}"
            )


class SceneRenderer:
    """One object's grasping scene with a movable egocentric camera."""

    def __init__(self, asset: ObjectAsset, config: RenderConfig) -> None:
        self.asset, self.config = asset, config
        size = config.render_size
        spec = entities.build_grasp_spec(
            asset, mass=asset.mass, scale=asset.scale, render=entities.RenderSettings(size, size)
        )
        spec.worldbody.add_camera(name=VIEW_CAMERA, pos=[0.0, 0.0, 1.0])
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        model, data = self.model, self.data
        mujoco.mj_forward(model, data)
        ego = model.camera(entities.EGO_CAMERA).id
        self._camera = model.camera(VIEW_CAMERA).id
        model.cam_fovy[self._camera] = model.cam_fovy[ego]
        self._ego_position = data.cam_xpos[ego].copy()
        forward = -data.cam_xmat[ego].reshape(3, 3)[:, 2]
        # The egocentric camera's look-at point: where its axis meets the table top.
        self._ego_target = self._ego_position + forward * (
            (entities.TABLE_TOP_Z - self._ego_position[2]) / forward[2]
        )
        hand_joints = [j for j in range(model.njnt) if j != model.joint(entities.OBJECT_JOINT).id]
        self._hand_qpos = model.jnt_qposadr[hand_joints]
        self._hand_range = model.jnt_range[hand_joints].copy()
        for name, limits in _ARM_SLIDES.items():
            self._hand_range[hand_joints.index(model.joint(name).id)] = limits
        self._object_qpos = int(model.jnt_qposadr[model.joint(entities.OBJECT_JOINT).id])
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in _OBJECT_GEOMS]
        self.affordance_geom = ids[1]
        """Geom id of the affordance faces (-1 when the object has none)."""
        self._object_geoms = [i for i in ids if i >= 0]
        self._colour = model.geom_rgba[self._object_geoms[0]].copy()
        self._renderer = RGBDRenderer(model, size, size)

    def close(self) -> None:
        self._renderer.close()

    def render(self, rng: np.random.Generator) -> tuple[ObjectView, dict]:
        """Draw a random view, render it, and return it with its parameters."""
        cfg, model, data = self.config, self.model, self.data
        yaw = float(rng.uniform(*reset_yaw_range(self.asset, cfg.yaw_range_deg)))
        position = self._ego_position + rng.uniform(-1, 1, 3) * cfg.position_jitter_m
        target = self._ego_target + rng.uniform(-1, 1, 3) * cfg.look_jitter_m
        hand_posed = bool(rng.random() < cfg.hand_pose_probability)
        recoloured = bool(rng.random() < cfg.recolour_probability)
        hand = rng.uniform(self._hand_range[:, 0], self._hand_range[:, 1])
        colour = np.append(rng.uniform(0.1, 1.0, 3), 1.0)

        mujoco.mj_resetData(model, data)
        if hand_posed:
            data.qpos[self._hand_qpos] = hand
        adr = self._object_qpos
        data.qpos[adr : adr + 3] = [0.0, 0.0, entities.TABLE_TOP_Z]
        half = np.deg2rad(yaw) / 2
        data.qpos[adr + 3 : adr + 7] = [np.cos(half), 0.0, 0.0, np.sin(half)]
        model.geom_rgba[self._object_geoms] = colour if recoloured else self._colour
        body = model.body(entities.OBJECT_BODY).id
        if cfg.views == "around":  # drawn after the egocentric draws: those stay as they were
            azimuth = rng.uniform(0.0, 2 * np.pi)
            elevation = np.deg2rad(rng.uniform(*AROUND_ELEVATION_DEG))
            distance = np.linalg.norm(self._ego_position - self._ego_target) * rng.uniform(0.9, 1.1)
            mujoco.mj_forward(model, data)
            centre = bounding_sphere(
                self.asset, self.asset.scale, data.xpos[body], data.xmat[body].reshape(3, 3)
            )[0]
            direction = np.array([
                np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                np.sin(elevation),
            ])  # fmt: skip
            position = centre + distance * direction + (position - self._ego_position)
            target = centre + (target - self._ego_target)
        rotation = entities.look_at_xyaxes(position, target).reshape(2, 3)
        matrix = np.column_stack([rotation[0], rotation[1], np.cross(rotation[0], rotation[1])])
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, matrix.ravel())
        model.cam_pos[self._camera], model.cam_quat[self._camera] = position, quat
        mujoco.mj_forward(model, data)

        sphere = bounding_sphere(
            self.asset, self.asset.scale, data.xpos[body], data.xmat[body].reshape(3, 3)
        )
        view = render_object_view(
            self._renderer, data, VIEW_CAMERA, sphere, cfg.image_size, cfg.crop_margin,
            segmentation=True,
        )  # fmt: skip
        params = {
            "yaw_deg": yaw,
            "hand_posed": hand_posed,
            "recoloured": recoloured,
            "camera": {
                "position": view.pose.position.tolist(),
                "rotation": view.pose.rotation.tolist(),
                "K": view.K.tolist(),
            },
            "crop": view.window.to_dict(),
            "object_position": data.xpos[body].tolist(),
            "object_rotation": data.xmat[body].reshape(3, 3).tolist(),
        }
        return view, params

    def affordance_mask(self, view: ObjectView) -> np.ndarray:
        """Pixels whose visible surface is the affordance geom."""
        return view.geoms == self.affordance_geom

    def object_mask(self, view: ObjectView) -> np.ndarray:
        """Pixels whose visible surface belongs to the object (its silhouette, unoccluded)."""
        assert view.geoms is not None  # the scene renders with segmentation
        return np.isin(view.geoms, self._object_geoms)
