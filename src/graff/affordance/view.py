"""Object-centred views: a square crop of an egocentric render around the object.

From the egocentric viewpoint a 10 cm object spans about 20 pixels of a 128-pixel image,
too few for a segmentation model to resolve a handle. Stage I therefore works on an
object-centred crop: the egocentric camera is rendered at a high resolution, a square
window around the projection of the object's bounding sphere is cut out (the camera is
unchanged, only the image is cropped, as an object detector's box would be) and resized to
the model's input size. The crop is itself a pinhole image with intrinsics
:func:`crop_intrinsics`, so the depth and mask of a crop back-project with
:func:`graff.sim.camera.backproject` exactly as a full image does.

Resampling: colour is resized with an anti-aliasing bilinear filter; depth and labels
(segmentation) are sampled at the crop pixels' centres (nearest), so every depth value and
label belongs to the same surface point and masks back-project onto the surface they label.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from PIL import Image

from graff.objects.asset import ObjectAsset
from graff.sim.camera import CameraPose, RGBDRenderer, intrinsics, project

CROP_MARGIN = 1.15
"""The crop's half-width is this many times the projected radius of the bounding sphere."""


@dataclass(frozen=True)
class CropWindow:
    """A square window of a full render: columns ``x0 .. x0+size``, rows ``y0 .. y0+size``."""

    x0: int
    y0: int
    size: int

    def to_dict(self) -> dict[str, int]:
        return {"x0": self.x0, "y0": self.y0, "size": self.size}


@dataclass(frozen=True)
class ObjectView:
    """An object-centred crop: colour, metric depth, optional per-pixel geom ids, camera."""

    rgb: np.ndarray
    """(S, S, 3) uint8."""
    depth: np.ndarray
    """(S, S) float32 metres along the viewing axis."""
    geoms: np.ndarray | None
    """(S, S) int32 geom id seen at each pixel (-1: none), when segmentation was rendered."""
    pose: CameraPose
    K: np.ndarray
    """Intrinsics of the crop (see :func:`crop_intrinsics`)."""
    window: CropWindow
    """Where the crop lies in the full render."""


def render_object_view(
    renderer: RGBDRenderer,
    data: mujoco.MjData,
    camera: str,
    sphere: tuple[np.ndarray, float],
    out_size: int,
    margin: float = CROP_MARGIN,
    segmentation: bool = False,
) -> ObjectView:
    """Render ``camera`` at the renderer's resolution and crop it around ``sphere``.

    ``sphere`` is the object's world bounding sphere (:func:`bounding_sphere`). With
    ``segmentation``, a second pass records which geom each pixel sees.
    """
    model = renderer.model
    renderer.update_scene(data, camera=camera)
    rgb, depth = renderer.render_rgbd()
    geoms = None
    if segmentation:
        renderer.enable_segmentation_rendering()
        try:
            ids, types = np.moveaxis(renderer.render(), -1, 0)
        finally:
            renderer.disable_segmentation_rendering()
        # int(): comparing an array with the pybind11 enum itself runs per element in Python.
        geoms = np.where(types == int(mujoco.mjtObj.mjOBJ_GEOM), ids, -1).astype(np.int32)
    height, width = depth.shape
    pose = CameraPose.of(data, camera)
    K = intrinsics(float(model.cam_fovy[model.camera(camera).id]), width, height)
    window = crop_window(*sphere, pose, K, (height, width), margin)
    return ObjectView(
        rgb=crop_rgb(rgb, window, out_size),
        depth=crop_nearest(depth, window, out_size),
        geoms=None if geoms is None else crop_nearest(geoms, window, out_size),
        pose=pose,
        K=crop_intrinsics(K, window, out_size),
        window=window,
    )


def bounding_sphere(
    asset: ObjectAsset, scale: float, position: np.ndarray, rotation: np.ndarray
) -> tuple[np.ndarray, float]:
    """World centre and radius (m) of a sphere holding the object's visual mesh.

    The centre is that of the mesh's axis-aligned box in the object frame.
    """
    vertices = np.asarray(asset.visual.vertices) * scale
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    radius = float(np.linalg.norm(vertices - centre, axis=1).max())
    return rotation @ centre + position, radius


def crop_window(
    centre: np.ndarray,
    radius: float,
    pose: CameraPose,
    K: np.ndarray,
    image_size: tuple[int, int],
    margin: float = CROP_MARGIN,
) -> CropWindow:
    """The square window framing a sphere, shifted (not clipped) to lie inside the image.

    ``image_size`` is the full render's (height, width). The half-width is the sphere's
    projected radius times ``margin`` (at the centre's depth); a window larger than the
    image is shrunk to the image's shorter side.
    """
    height, width = image_size
    pixel, depth = project(np.asarray(centre, dtype=float)[None], pose, K)
    if depth[0] <= 0:
        raise ValueError("crop_window: the object is behind the camera")
    half = margin * K[1, 1] * radius / depth[0]
    size = int(min(max(round(2 * half), 8), height, width))
    x0 = int(np.clip(round(pixel[0, 0] - size / 2), 0, width - size))
    y0 = int(np.clip(round(pixel[0, 1] - size / 2), 0, height - size))
    return CropWindow(x0, y0, size)


def crop_intrinsics(K: np.ndarray, window: CropWindow, out_size: int) -> np.ndarray:
    """Intrinsics of the crop ``window`` of an image with intrinsics ``K``, resized to
    ``out_size`` pixels square."""
    s = out_size / window.size
    return np.array(
        [
            [K[0, 0] * s, 0.0, (K[0, 2] - window.x0) * s],
            [0.0, K[1, 1] * s, (K[1, 2] - window.y0) * s],
            [0.0, 0.0, 1.0],
        ]
    )


def crop_pixel_sources(window: CropWindow, out_size: int) -> np.ndarray:
    """Full-image index (row or column offset) of each crop pixel's centre, (out_size,)."""
    centres = (np.arange(out_size) + 0.5) * window.size / out_size
    return np.minimum(np.floor(centres).astype(int), window.size - 1)


def crop_rgb(rgb: np.ndarray, window: CropWindow, out_size: int) -> np.ndarray:
    """The window of an (H, W, 3) uint8 image, resized (anti-aliased bilinear)."""
    patch = rgb[window.y0 : window.y0 + window.size, window.x0 : window.x0 + window.size]
    resized = Image.fromarray(np.ascontiguousarray(patch)).resize(
        (out_size, out_size), Image.Resampling.BILINEAR
    )
    return np.asarray(resized)


def crop_nearest(image: np.ndarray, window: CropWindow, out_size: int) -> np.ndarray:
    """The window of a depth or label image, sampled at the crop pixels' centres."""
    index = crop_pixel_sources(window, out_size)
    return image[window.y0 + index[:, None], window.x0 + index[None, :]]
