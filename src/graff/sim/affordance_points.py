"""Affordance points: sampling, pluggable sources, tracking, and their image channel.

At reset an :class:`AffordanceSource` gives N points in the object frame (ground truth from
the object asset, or a Stage I predictor that sees the first frame). A
:class:`PointTracker` moves them rigidly with the object's pose (the paper's perfect
tracking), optionally with noise and tracking failures that freeze them.
"""

from __future__ import annotations

import functools
from typing import Protocol

import mujoco
import numpy as np

from graff.objects.asset import ObjectAsset
from graff.sim.camera import CameraPose, project


def farthest_point_sampling(points: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` points spread by farthest-point sampling (deterministic).

    Starts from the point nearest the centroid; with fewer than ``n`` points, indices repeat
    cyclically so the output always has ``n`` entries.
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        raise ValueError("farthest_point_sampling: no points to sample from")
    first = int(np.argmin(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    chosen = [first]
    dist = np.linalg.norm(points - points[first], axis=1)
    for _ in range(min(n, len(points)) - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(points - points[nxt], axis=1))
    idx = np.asarray(chosen)
    return np.resize(idx, n)


class ResetScene(Protocol):
    """What an affordance source may look at when an episode starts (``GraspEnv`` is one)."""

    @property
    def model(self) -> mujoco.MjModel: ...

    @property
    def data(self) -> mujoco.MjData: ...

    @property
    def asset(self) -> ObjectAsset: ...

    @property
    def object_scale(self) -> float: ...

    def object_pose(self) -> tuple[np.ndarray, np.ndarray]: ...


class AffordanceSource(Protocol):
    """Where the N affordance points come from at the start of an episode."""

    def points_at_reset(self, env: ResetScene) -> np.ndarray:
        """(N, 3) points in the object frame (metres, simulated scale)."""
        ...


class _SampledSource:
    """Farthest-point samples of an object-frame point set (:meth:`region`), cached per
    object and scale."""

    def __init__(self, num_points: int) -> None:
        self.num_points = num_points
        self._cache: dict[tuple[str, float], np.ndarray] = {}

    def points_at_reset(self, env: ResetScene) -> np.ndarray:
        asset, scale = env.asset, env.object_scale
        key = (asset.name, scale)
        if key not in self._cache:
            region = self.region(asset)
            self._cache[key] = region[farthest_point_sampling(region, self.num_points)] * scale
        return self._cache[key]

    def region(self, asset: ObjectAsset) -> np.ndarray:
        """The object-frame points (unscaled) the N points are sampled from."""
        raise NotImplementedError


class GroundTruthSource(_SampledSource):
    """Farthest-point samples of the object asset's affordance region (contact > 0.5)."""

    def region(self, asset: ObjectAsset) -> np.ndarray:
        region = asset.affordance_points
        if len(region) == 0:
            raise ValueError(
                f"object {asset.name!r} has no ground-truth affordance region "
                "(no contact map); use affordance_source='predicted' (Stage I) or "
                "'surface' (anywhere on the object)"
            )
        return region


class SurfaceSource(_SampledSource):
    """Farthest-point samples of the object's whole surface: no knowledge of where to hold
    it (for objects without a contact map, such as imported meshes, or as a no-affordance
    control)."""

    def region(self, asset: ObjectAsset) -> np.ndarray:
        return np.asarray(asset.visual.vertices)


class PointTracker:
    """Tracks object-frame points through the object's pose, with optional failures.

    During a tracking failure the reported points freeze at their last tracked position.
    """

    def __init__(self, failure_rate: float, failure_steps: int, noise_std: float) -> None:
        self.failure_rate = failure_rate
        self.failure_steps = failure_steps
        self.noise_std = noise_std
        self.local = np.zeros((0, 3))
        self.tracked = np.zeros((0, 3))
        self._frozen_for = 0

    def reset(self, local_points: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> None:
        self.local = np.asarray(local_points, dtype=np.float64)
        self._frozen_for = 0
        self.tracked = self.true_points(position, rotation)

    def true_points(self, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """World positions of the points for an object pose (rotation: 3x3 matrix)."""
        return self.local @ rotation.T + position

    def update(self, true_points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Advance one step from the true world points (see :meth:`true_points`).

        Returns the tracked points: frozen during a tracking failure, noisy if configured.
        """
        if self._frozen_for > 0:
            self._frozen_for -= 1
            return self.tracked
        if self.failure_rate > 0 and rng.random() < self.failure_rate:
            self._frozen_for = self.failure_steps - 1
            return self.tracked
        points = true_points
        if self.noise_std > 0:
            points = points + rng.normal(0.0, self.noise_std, size=points.shape)
        self.tracked = points
        return points

    @property
    def frozen(self) -> bool:
        return self._frozen_for > 0


def affordance_channel(
    points: np.ndarray, pose: CameraPose, K: np.ndarray, height: int, width: int, sigma_px: float
) -> np.ndarray:
    """The affordance image channel: projected points densified by a distance transform.

    Each pixel is ``255 * exp(-d / sigma_px)`` (as uint8) with ``d`` the Euclidean pixel
    distance to the nearest projected point in view; all zero when none is in view. Because
    the value is monotone in ``d``, it equals the per-pixel maximum of one kernel stamped at
    each point, which is computed here only where it is non-zero: the result is identical to
    ``scipy.ndimage.distance_transform_edt`` followed by the exponential, at a fraction of
    the cost.
    """
    pixels, depth = project(points, pose, K)
    cols = np.floor(pixels[:, 0]).astype(int)
    rows = np.floor(pixels[:, 1]).astype(int)
    visible = (depth > 0) & (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
    out = np.zeros((height, width), dtype=np.uint8)
    kernel = _stamp_kernel(float(sigma_px))
    radius = kernel.shape[0] // 2
    for row, col in zip(rows[visible], cols[visible], strict=True):
        r0, r1 = max(row - radius, 0), min(row + radius + 1, height)
        c0, c1 = max(col - radius, 0), min(col + radius + 1, width)
        patch = kernel[r0 - row + radius : r1 - row + radius, c0 - col + radius : c1 - col + radius]
        np.maximum(out[r0:r1, c0:c1], patch, out=out[r0:r1, c0:c1])
    return out


@functools.lru_cache(maxsize=8)
def _stamp_kernel(sigma_px: float) -> np.ndarray:
    """``255 * exp(-d / sigma)`` as uint8 on a square just large enough to hold every value >= 1."""
    radius = int(np.ceil(sigma_px * np.log(255.0)))
    offsets = np.arange(-radius, radius + 1)
    distance = np.hypot(offsets[:, None], offsets[None, :])
    return (255.0 * np.exp(-distance / sigma_px)).astype(np.uint8)
