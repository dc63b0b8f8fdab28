"""Pure functions: camera geometry, the affordance channel, rewards, point sampling."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from graff.sim import rewards
from graff.sim.affordance_points import (
    PointTracker,
    affordance_channel,
    farthest_point_sampling,
)
from graff.sim.camera import CameraPose, backproject, intrinsics, project


def tilted_pose() -> CameraPose:
    angle = np.deg2rad(30)
    rotation = np.array(
        [[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]]
    )
    return CameraPose(np.array([0.1, -0.4, 0.6]), rotation)


def test_project_then_backproject_round_trip():
    pose, K = tilted_pose(), intrinsics(60, 96, 64)
    rng = np.random.default_rng(0)
    # Points in front of the camera (along its -z axis).
    local = np.column_stack(
        [rng.uniform(-0.1, 0.1, 50), rng.uniform(-0.1, 0.1, 50), -rng.uniform(0.3, 0.8, 50)]
    )
    world = local @ pose.rotation.T + pose.position
    pixels, depth = project(world, pose, K)
    cols, rows = np.floor(pixels).astype(int).T
    inside = (cols >= 0) & (cols < 96) & (rows >= 0) & (rows < 64)
    image = np.zeros((64, 96))
    image[rows[inside], cols[inside]] = depth[inside]
    mask = image > 0
    recovered = backproject(image, mask, pose, K)
    # Each recovered point is within half a pixel footprint of one original point.
    nearest = np.linalg.norm(recovered[:, None] - world[None, inside], axis=-1).min(axis=1)
    footprint = depth.max() / K[0, 0]
    assert nearest.max() < footprint


def test_intrinsics_match_the_field_of_view():
    K = intrinsics(90.0, 100, 100)
    assert K[1, 1] == pytest.approx(50.0)
    assert K[0, 2] == 50 and K[1, 2] == 50


def test_affordance_channel_equals_the_distance_transform():
    pose, K = tilted_pose(), intrinsics(60, 64, 64)
    rng = np.random.default_rng(1)
    local = np.column_stack(
        [rng.uniform(-0.2, 0.2, 20), rng.uniform(-0.2, 0.2, 20), -rng.uniform(0.4, 0.6, 20)]
    )
    world = local @ pose.rotation.T + pose.position
    channel = affordance_channel(world, pose, K, 64, 64, sigma_px=3.0)
    pixels, _ = project(world, pose, K)
    cols, rows = np.floor(pixels).astype(int).T
    inside = (cols >= 0) & (cols < 64) & (rows >= 0) & (rows < 64)
    seeds = np.ones((64, 64), dtype=bool)
    seeds[rows[inside], cols[inside]] = False
    expected = (255 * np.exp(-ndimage.distance_transform_edt(seeds) / 3.0)).astype(np.uint8)
    assert np.array_equal(channel, expected)


def test_affordance_channel_is_empty_when_nothing_is_in_view():
    pose, K = tilted_pose(), intrinsics(60, 32, 32)
    behind = pose.position + pose.rotation[:, 2] * 0.5  # +z of the camera: behind it
    assert affordance_channel(behind[None], pose, K, 32, 32, 2.0).max() == 0


def test_chamfer_distance_known_case():
    a = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    b = np.array([[0.0, 0, 0]])
    # a->b: mean(0, 1) = 0.5; b->a: 0 -> average of both directions 0.25
    assert rewards.chamfer_distance(a, b) == pytest.approx(0.25)
    assert rewards.chamfer_distance(a, a) == 0.0


def test_prior_rewards_are_zero_within_threshold_and_continuous():
    assert rewards.hinge_distance_penalty(0.04, 0.05) == 0.0
    assert rewards.hinge_distance_penalty(0.05, 0.05) == 0.0
    assert rewards.hinge_distance_penalty(0.15, 0.05) == pytest.approx(-0.10)
    palm, com = np.zeros(3), np.array([0.0, 0.3, 0.4])
    assert rewards.com_reward(palm, com, 0.05) == pytest.approx(-0.45)
    assert rewards.success_reward(True) == 1.0
    assert rewards.success_reward(False) == 0.0


def test_farthest_point_sampling_spreads_points():
    rng = np.random.default_rng(0)
    cluster = rng.normal(0, 0.001, (500, 3))
    corners = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    points = np.vstack([cluster, corners])
    idx = farthest_point_sampling(points, 5)
    assert set(range(500, 504)) <= set(idx.tolist())
    assert len(farthest_point_sampling(corners, 10)) == 10  # repeats when too few
    with pytest.raises(ValueError, match="no points"):
        farthest_point_sampling(np.zeros((0, 3)), 3)


def test_tracker_follows_the_pose_and_adds_noise():
    local = np.array([[0.1, 0, 0], [0, 0.2, 0]])
    tracker = PointTracker(failure_rate=0.0, failure_steps=20, noise_std=0.01)
    rotation = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # 90 degrees about z
    tracker.reset(local, np.zeros(3), np.eye(3))
    truth = tracker.true_points(np.array([1.0, 0, 0]), rotation)
    assert np.allclose(truth, [[1.0, 0.1, 0], [0.8, 0, 0]])
    tracked = tracker.update(truth, np.random.default_rng(0))
    assert 0 < np.abs(tracked - truth).max() < 0.05


@pytest.mark.slow
def test_rendering_then_training_in_one_process():
    """Mesa's EGL and triton (torch's optimisers) both bundle LLVM: triton imported after a
    GL context segfaulted the process. Render first, then build an optimiser."""
    script = (
        "import gymnasium as gym, graff, torch\n"
        "env = gym.make('graff/Grasp-v0', object='mug', obs=('image',), image_size=(32, 32))\n"
        "env.reset(seed=0)\n"
        "torch.optim.Adam([torch.zeros(1, requires_grad=True)])\n"
        "print('ok')\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0 and "ok" in result.stdout, result.stderr[-2000:]


def test_the_video_camera_follows_a_lifted_object_sideways_and_up():
    import mujoco
    import numpy as np

    from graff.sim.entities import FOLLOW_FULL_RISE, THIRD_PERSON_POSE, follow_camera

    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='0.02'/></body></worldbody></mujoco>"
    )
    data = mujoco.MjData(model)
    target = np.array(THIRD_PERSON_POSE[1])
    data.qpos[:3] = [target[0], target[1], 0.0]
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(follow_camera(data, 1).lookat, target)  # at rest on the table
    data.qpos[:3] = [0.3, -0.4, 2 * FOLLOW_FULL_RISE]  # lifted high and carried aside
    mujoco.mj_kinematics(model, data)
    lookat = follow_camera(data, 1).lookat
    np.testing.assert_allclose(lookat[:2], [0.3, -0.4])
    assert lookat[2] == pytest.approx(target[2] + 2 * FOLLOW_FULL_RISE)


def test_directed_distances_measure_error_and_miss_on_known_sets():
    region = np.random.default_rng(0).uniform(-0.05, 0.05, size=(2000, 3))
    error, miss = rewards.directed_distances(region, region)
    assert error == 0.0 and miss == 0.0
    lifted = region[:20] + np.array([0.0, 0.0, 1.0])  # 1 m above a 10 cm cube's points
    gaps = np.linalg.norm(lifted[:, None] - region[None], axis=2)
    error, miss = rewards.directed_distances(lifted, region)
    assert error == pytest.approx(gaps.min(axis=1).mean())
    assert miss == pytest.approx(gaps.min(axis=0).mean())
    corner = np.zeros((1, 3))  # one point on a two-point region 2 cm long
    assert rewards.directed_distances(corner, np.array([[0.0, 0, 0], [0.02, 0, 0]])) == (0.0, 0.01)
    with pytest.raises(ValueError, match="at least one"):
        rewards.directed_distances(np.zeros((0, 3)), region)
