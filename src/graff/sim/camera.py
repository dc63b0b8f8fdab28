"""Pinhole camera geometry and an RGB-D renderer (colour and depth from one render pass).

Conventions: MuJoCo cameras look along their local -z with +y up and +x right; images are
row-major with row 0 at the top. ``K`` is the 3x3 intrinsic matrix in pixels.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class CameraPose:
    """A camera's world position and rotation (columns: camera x, y, z axes in world)."""

    position: np.ndarray
    rotation: np.ndarray

    @classmethod
    def of(cls, data: mujoco.MjData, camera: str | int) -> CameraPose:
        cam = data.camera(camera)
        return cls(np.array(cam.xpos), np.array(cam.xmat).reshape(3, 3))


def intrinsics(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """Intrinsic matrix of a MuJoCo camera with vertical field of view ``fovy_deg``."""
    focal = 0.5 * height / np.tan(np.deg2rad(fovy_deg) / 2)
    return np.array([[focal, 0, width / 2], [0, focal, height / 2], [0, 0, 1.0]])


def project(points: np.ndarray, pose: CameraPose, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) to pixel coordinates (N, 2) as (u = column, v = row), and depth (N,).

    Depth is the distance along the viewing axis; points behind the camera get depth <= 0.
    """
    local = (points - pose.position) @ pose.rotation  # camera-frame coordinates
    depth = -local[:, 2]
    safe = np.where(np.abs(depth) < 1e-9, 1e-9, depth)
    u = K[0, 0] * local[:, 0] / safe + K[0, 2]
    v = -K[1, 1] * local[:, 1] / safe + K[1, 2]
    return np.stack([u, v], axis=1), depth


def backproject(depth: np.ndarray, mask: np.ndarray, pose: CameraPose, K: np.ndarray) -> np.ndarray:
    """World points (K, 3) of the pixels where ``mask`` is True, from a metric depth image."""
    rows, cols = np.nonzero(mask)
    z = depth[rows, cols]
    # Pixel centres are at integer + 0.5 in the projection above.
    x = (cols + 0.5 - K[0, 2]) * z / K[0, 0]
    y = -(rows + 0.5 - K[1, 2]) * z / K[1, 1]
    local = np.stack([x, y, -z], axis=1)
    return local @ pose.rotation.T + pose.position


def ndc_to_metric_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """Convert MuJoCo's reversed-Z depth buffer (``mjDEPTH_ZEROFAR``) to metres.

    Mirrors ``mujoco.Renderer``'s conversion for perspective cameras.
    """
    zfar, znear = np.float32(far), np.float32(near)
    c_coef = -(zfar + znear) / (zfar - znear)
    d_coef = -(np.float32(2) * zfar * znear) / (zfar - znear)
    c_coef = np.float32(-0.5) * c_coef - np.float32(0.5)
    d_coef = np.float32(-0.5) * d_coef
    return (d_coef / (buffer.astype(np.float64) + c_coef)).astype(np.float32)


@functools.cache
def load_triton_before_gl() -> None:
    """Import triton, when installed, before the first OpenGL context of the process.

    Mesa's software renderer (llvmpipe, behind ``MUJOCO_GL=egl`` here) and triton (pulled in
    by torch's optimisers) each carry their own LLVM: importing triton after a Mesa context
    exists segfaults the process, importing it first is fine (0.15 s, once).
    """
    if importlib.util.find_spec("triton") is not None:
        importlib.import_module("triton")


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A ``mujoco.Renderer``, safe to create before torch trains (see above)."""
    load_triton_before_gl()
    return mujoco.Renderer(model, height=height, width=width)


class RGBDRenderer(mujoco.Renderer):
    """``mujoco.Renderer`` that reads colour and metric depth from a single render pass."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int) -> None:
        load_triton_before_gl()
        super().__init__(model, height=height, width=width)
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)
        self._depth = np.empty((height, width), dtype=np.float32)

    def render_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        """Colour (H, W, 3) uint8 and depth (H, W) float32 metres of the current scene."""
        if self._gl_context:
            self._gl_context.make_current()
        mujoco.mjr_render(self._rect, self._scene, self._mjr_context)
        mujoco.mjr_readPixels(self._rgb, self._depth, self._rect, self._mjr_context)
        extent = self._model.stat.extent
        depth = ndc_to_metric_depth(
            self._depth,
            self._model.vis.map.znear * extent,
            self._model.vis.map.zfar * extent,
        )
        return np.flipud(self._rgb).copy(), np.flipud(depth).copy()
