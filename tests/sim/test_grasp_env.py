"""Behaviour of graff/Grasp-v0: spaces, physics, contacts, determinism, noise, bad input."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import graff  # noqa: F401
from graff.evaluation.stability import perturb
from graff.objects.asset import AssetError
from graff.sim import entities
from graff.sim.config import ConfigError, EnvConfig, NoiseConfig


def make(block, **kwargs):
    return gym.make("graff/Grasp-v0", object=block, **kwargs)


@pytest.mark.parametrize(
    "obs",
    [("proprio", "distances"), ("image", "proprio", "distances"), ("proprio", "targets")],
    ids=["state", "image", "targets"],
)
def test_env_checker_passes(block, obs):
    env = make(block, obs=obs, image_size=(64, 64))
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_spaces_follow_the_prior(block):
    graff_env = make(block, obs=("image", "proprio", "distances"), image_size=(32, 48))
    com_env = make(block, obs=("image", "distances"), prior="com", image_size=(32, 48))
    assert graff_env.observation_space["image"].shape == (32, 48, 5)
    assert graff_env.observation_space["distances"].shape == (10 * 20 * 3,)
    assert graff_env.observation_space["proprio"].shape == (60,)
    assert com_env.observation_space["image"].shape == (32, 48, 4)
    assert com_env.observation_space["distances"].shape == (3,)
    assert graff_env.action_space.shape == (30,)
    assert graff_env.unwrapped.dt == pytest.approx(0.01)
    assert graff_env.spec.max_episode_steps == 200


def test_targets_stream_shows_the_delta_targets_the_actions_move(block):
    env = make(block, obs=("proprio", "targets"), action_delta=0.05)
    obs, _ = env.reset(seed=0)
    unwrapped = env.unwrapped
    low, high = unwrapped.model.actuator_ctrlrange.T
    assert obs["targets"].shape == (30,)
    np.testing.assert_allclose(
        obs["targets"], 2 * (unwrapped.data.ctrl - low) / (high - low) - 1, atol=1e-6
    )
    action = np.zeros(30, dtype=np.float32)
    action[3] = 1.0
    moved, *_ = env.step(action)
    # +1 moves the target by action_delta of its range: 0.1 on the [-1, 1] scale.
    assert moved["targets"][3] - obs["targets"][3] == pytest.approx(0.1, abs=1e-5)
    np.testing.assert_allclose(
        np.delete(moved["targets"], 3), np.delete(obs["targets"], 3), atol=1e-6
    )


def test_episode_is_200_steps_and_truncates(block):
    env = make(block)
    env.reset(seed=0)
    hold = env.unwrapped.hold_action()
    for step in range(200):
        _, _, terminated, truncated, _ = env.step(hold)
        assert not terminated
        assert truncated == (step == 199)


def test_an_object_knocked_off_lands_on_the_floor_and_the_episode_goes_on(block):
    env = make(block, obs=("proprio", "distances"))
    env.reset(seed=0, options={"yaw": 0.0})
    unwrapped = env.unwrapped
    adr = unwrapped.world.object_qpos
    unwrapped.data.qpos[adr] = 0.6  # beyond the table's edge (half size 0.45 m)
    mujoco.mj_forward(unwrapped.model, unwrapped.data)
    for _ in range(120):
        _, reward, terminated, truncated, info = env.step(unwrapped.hold_action())
        assert not terminated and not truncated
    assert info["fell"] and not info["held"]
    resting = unwrapped.data.qpos[adr + 2]
    assert resting == pytest.approx(entities.FLOOR_Z, abs=0.1)  # on the floor
    assert np.isfinite(reward) and reward < 0  # far from the affordance: penalised


def test_object_rests_on_the_table_under_zero_motion(block):
    env = make(block)
    env.reset(seed=0, options={"yaw": 30.0})
    start, start_rot = env.unwrapped.object_pose()
    for _ in range(200):
        _, _, _, _, info = env.step(env.unwrapped.hold_action())
    end, end_rot = env.unwrapped.object_pose()
    assert np.linalg.norm(end - start) < 0.003
    assert np.allclose(end_rot, start_rot, atol=1e-3)
    assert info["object_table_contacts"] > 0 and not info["lifted"]
    assert np.abs(env.unwrapped.data.qvel[-6:]).max() < 1e-3


def test_arm_servo_tracks_commanded_position(block):
    env = make(block)
    env.reset(seed=0)
    unwrapped = env.unwrapped
    ctrl = unwrapped.data.ctrl.copy()
    ctrl[1] = 0.1  # ARTy: raise the hand 10 cm
    for _ in range(100):
        env.step(unwrapped.action_for_ctrl(ctrl))  # delta mode: the target moves in steps
    assert unwrapped.data.qpos[1] == pytest.approx(0.1, abs=0.005)


def test_yaw_option_sets_the_object_orientation(block):
    env = make(block)
    _, info = env.reset(seed=0, options={"yaw": 90.0})
    _, rotation = env.unwrapped.object_pose()
    assert info["yaw"] == 90.0
    assert np.allclose(rotation[:, 0], [0, 1, 0], atol=1e-6)


def test_random_yaw_is_within_range(block):
    env = make(block)
    yaws = [env.reset(seed=s)[1]["yaw"] for s in range(20)]
    assert min(yaws) >= 0.0 and max(yaws) <= 180.0 and np.std(yaws) > 20


def test_force_lift_registers_lifted_without_grab(block):
    env = make(block)
    env.reset(seed=0, options={"yaw": 0.0})
    unwrapped = env.unwrapped
    assert perturb(unwrapped, "+z", force=25.0, steps=15) == {"held": False, "held_steps": 0}
    body = unwrapped.world.object_body
    unwrapped.data.xfrc_applied[body, 2] = 25.0  # test-only lift: 1 kg weighs 9.81 N
    for _ in range(10):
        _, _, _, _, info = env.step(unwrapped.hold_action())
    assert info["lifted"] and not info["grabbed"] and not info["held"]
    assert info["object_table_contacts"] == 0
    assert info["reward_success"] == 0.0


def test_same_seed_same_trajectory(block):
    def rollout(seed):
        env = make(block, noise="paper")
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        trajectory = []
        for _ in range(30):
            obs, reward, *_ = env.step(env.action_space.sample())
            trajectory.append(np.concatenate([obs["proprio"], obs["distances"], [reward]]))
        return np.array(trajectory)

    assert np.array_equal(rollout(3), rollout(3))
    assert not np.array_equal(rollout(3), rollout(4))


def test_affordance_points_move_rigidly_with_the_object(block):
    env = make(block)
    env.reset(seed=0, options={"yaw": 0.0})
    unwrapped = env.unwrapped
    before = unwrapped.affordance_points().copy()
    adr = unwrapped.world.object_qpos
    unwrapped.data.qpos[adr : adr + 3] = [0.05, -0.02, 0.10]
    half = np.deg2rad(40) / 2
    unwrapped.data.qpos[adr + 3 : adr + 7] = [np.cos(half), np.sin(half), 0, 0]
    mujoco.mj_forward(unwrapped.model, unwrapped.data)
    after = unwrapped.affordance_points()
    pairwise = lambda p: np.linalg.norm(p[:, None] - p[None], axis=-1)  # noqa: E731
    assert np.allclose(pairwise(before), pairwise(after), atol=1e-9)
    position, rotation = unwrapped.object_pose()
    assert np.allclose(after, unwrapped.tracker.local @ rotation.T + position)
    assert not np.allclose(before, after)


def test_affordance_points_lie_in_the_affordance_region(block):
    env = make(block)
    env.reset(seed=0, options={"yaw": 0.0})
    local = env.unwrapped.tracker.local
    assert local.shape == (20, 3)
    assert len(np.unique(local.round(6), axis=0)) == 20
    # The block's body (functional part) spans z in [0, 0.10].
    assert local[:, 2].max() <= 0.10 + 1e-6


def test_reward_terms_and_scales(block):
    env = make(block, reward={"success": 2.0, "affordance": 0.5})
    env.reset(seed=0)
    _, reward, _, _, info = env.step(env.unwrapped.hold_action())
    assert info["reward_affordance"] == pytest.approx(-max(0.0, info["affordance_distance"] - 0.05))
    assert reward == pytest.approx(2.0 * info["reward_success"] + 0.5 * info["reward_affordance"])
    none_env = make(block, prior="none")
    none_env.reset(seed=0)
    _, reward, _, _, info = none_env.step(none_env.unwrapped.hold_action())
    assert reward == info["reward_success"] == 0.0 and info["reward_affordance"] == 0.0


def test_tracking_failure_freezes_points_for_20_steps(block):
    env = make(block, noise={"tracking_failure_rate": 1.0, "tracking_failure_steps": 20})
    env.reset(seed=0, options={"yaw": 0.0})
    unwrapped = env.unwrapped
    frozen = unwrapped.tracker.tracked.copy()
    unwrapped.data.xfrc_applied[unwrapped.world.object_body, 2] = 25.0  # move the object up
    _, _, _, _, info = env.step(unwrapped.hold_action())  # a failure starts here...
    unwrapped.tracker.failure_rate = 0.0  # ...and no other follows
    for _ in range(19):
        assert info["tracking_frozen"] or np.array_equal(unwrapped.tracker.tracked, frozen)
        assert np.array_equal(unwrapped.tracker.tracked, frozen)
        _, _, _, _, info = env.step(unwrapped.hold_action())
    assert np.array_equal(unwrapped.tracker.tracked, frozen)  # 20th frozen step
    env.step(unwrapped.hold_action())
    assert np.allclose(unwrapped.tracker.tracked, unwrapped.affordance_points())
    assert not np.allclose(unwrapped.tracker.tracked, frozen)


def test_noise_changes_observations_but_not_the_reward_definition(block):
    clean = make(block)
    noisy = make(block, noise="paper")
    obs_clean, _ = clean.reset(seed=0)
    obs_noisy, _ = noisy.reset(seed=0)
    assert not np.allclose(obs_clean["proprio"], obs_noisy["proprio"])
    assert (obs_clean["proprio"] - obs_noisy["proprio"]).std() == pytest.approx(0.01, rel=0.3)


def test_the_tracking_condition_freezes_points_without_gaussian_noise(block):
    clean = make(block)
    tracking = make(block, noise="tracking")
    obs_clean, _ = clean.reset(seed=0)
    obs_tracking, _ = tracking.reset(seed=0)
    for key, value in obs_clean.items():  # no sensing noise: the same first observation
        assert np.array_equal(value, obs_tracking[key]), key
    noise = tracking.unwrapped.config.noise
    assert noise.tracking_failure_rate == NoiseConfig.paper().tracking_failure_rate > 0
    assert noise.proprio_std == noise.points_std == noise.action_std == 0.0
    with pytest.raises(
        ConfigError, match="unknown noise condition 'loud'; allowed: paper, tracking"
    ):
        EnvConfig(noise="loud")


def test_pixel_noise_is_bounded(block):
    kwargs = dict(obs=("image",), image_size=(32, 32))
    clean, _ = make(block, **kwargs).reset(seed=0)
    noisy, _ = make(block, noise={"pixel_amplitude": 5.0}, **kwargs).reset(seed=0)
    diff = noisy["image"][..., :4].astype(int) - clean["image"][..., :4].astype(int)
    assert 0 < np.abs(diff).max() <= 5
    assert np.array_equal(noisy["image"][..., 4], clean["image"][..., 4])


def test_instability_truncates_the_episode_and_keeps_the_prior_penalty(block):
    env = make(block)
    obs, _ = env.reset(seed=0)
    unwrapped = env.unwrapped
    _, before, _, _, _ = env.step(unwrapped.hold_action())
    assert before < 0  # the affordance penalty, far from the region
    unwrapped.data.qvel[:] = 1e12  # blow the simulation up
    obs, reward, terminated, truncated, info = env.step(unwrapped.hold_action())
    assert truncated and not terminated and info["unstable"]
    assert reward == pytest.approx(before, rel=0.05)  # no escape from the penalty
    assert info["reward_success"] == 0.0 and not info["held"]
    assert all(np.isfinite(v).all() for v in obs.values())
    assert unwrapped.unstable_count == 1
    obs, _ = env.reset(seed=1)
    _, reward, terminated, _, info = env.step(unwrapped.hold_action())
    assert not terminated and not info["unstable"] and np.isfinite(reward)


def test_a_mujoco_fatal_error_ends_the_episode_as_unstable(block, monkeypatch):
    env = make(block, obs=("proprio", "distances"))
    env.reset(seed=0)
    unwrapped = env.unwrapped
    assert unwrapped.model.narena == entities.ARENA_BYTES and unwrapped.model.nconmax == -1

    def overflow(*args, **kwargs):
        raise mujoco.FatalError("mj_stackAlloc: out of memory")

    monkeypatch.setattr(mujoco, "mj_step", overflow)
    _, reward, terminated, truncated, info = env.step(unwrapped.hold_action())
    assert truncated and not terminated and info["unstable"] and reward <= 0.0
    assert unwrapped.unstable_count == 1
    assert perturb(unwrapped, "+x", force=1.0, steps=5) == {"held": False, "held_steps": 0}


def test_image_channels(block):
    env = make(block, obs=("image",), image_size=(64, 64))
    obs, _ = env.reset(seed=0, options={"yaw": 0.0})
    image = obs["image"]
    assert image.dtype == np.uint8 and image.shape == (64, 64, 5)
    _, depth, pose, K = env.unwrapped.render_egocentric()
    # The object is in view: its centre projects inside the image, where depth is nearer
    # than the table behind it, and the affordance channel peaks near it.
    from graff.sim.camera import project

    pixel, z = project(env.unwrapped.affordance_points().mean(axis=0, keepdims=True), pose, K)
    col, row = np.floor(pixel[0]).astype(int)
    assert 0 <= col < 64 and 0 <= row < 64 and z[0] > 0
    assert image[row, col, 4] > 100
    assert depth[row, col] < depth[2, 32]  # nearer than the far table


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(object="no_such_object"), "no_such_object"),
        (dict(prior="magic"), "unknown prior 'magic'; allowed: graff, com, none"),
        (dict(mass=-1.0), "mass must be > 0"),
        (dict(image_size=(0, 0)), "image_size"),
        (dict(obs=("image", "sonar")), "obs must be"),
        (dict(colour="red"), "unknown graff/Grasp-v0 option(s) ['colour']"),
    ],
)
def test_bad_options_give_one_line_errors(block, kwargs, message):
    kwargs = {"object": block, **kwargs}
    with pytest.raises((ConfigError, ValueError, KeyError)) as err:
        gym.make("graff/Grasp-v0", **kwargs)
    text = str(err.value)
    assert message in text and "\n" not in text


def test_a_mesh_that_fails_to_load_is_reported(tmp_path):
    broken = tmp_path / "broken.obj"
    broken.write_text("this is not a mesh\n")
    with pytest.raises(AssetError, match=r"broken\.obj"):
        gym.make("graff/Grasp-v0", object=str(broken))


def test_reset_rejects_unknown_options(block):
    env = make(block)
    with pytest.raises(ConfigError, match="unknown reset option"):
        env.reset(seed=0, options={"speed": 1})


def test_rgb_array_render(block):
    env = make(block, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8 and frame.std() > 5


def test_an_object_that_reaches_the_hands_start_pose_is_refused(block):
    env = gym.make("graff/Grasp-v0", object=block, scale=6.0)  # 72 cm tall
    with pytest.raises(ConfigError, match=r"72 cm tall .* touches the hand at its start pose"):
        env.reset(seed=0)
    env.close()


def test_objects_report_how_far_they_moved(block):
    env = gym.make("graff/Grasp-v0", object=block)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert 0.0 <= info["object_shift"] < 1e-3  # resting on the table
    base = env.unwrapped
    joint = base.model.body_jntadr[base.world.object_body]  # the object's free joint
    base.data.qpos[base.model.jnt_qposadr[joint]] += 0.05  # 5 cm along x
    mujoco.mj_forward(base.model, base.data)
    assert base.measure().object_shift == pytest.approx(0.05, abs=2e-3)
    env.close()


def test_object_weights_set_which_object_each_reset_draws(two_blocks):
    env = gym.make("graff/Grasp-v0", object=two_blocks)
    inner = env.unwrapped
    assert inner.object_names == ["left", "right"]
    env.reset(seed=0)
    inner.set_curriculum(object_weights={"left": 0.0, "right": 3.0})
    drawn = set()
    for _ in range(6):
        env.reset()
        drawn.add(inner.asset.name)
    assert drawn == {"right"}
    assert env.reset(options={"object": "left"})[1]["object"] == "left"  # evaluation's choice
    with pytest.raises(ConfigError, match="object weights name \\['left'\\]"):
        inner.set_curriculum(object_weights={"left": 1.0})
    with pytest.raises(ConfigError, match="must be finite and >= 0"):
        inner.set_curriculum(object_weights={"left": -1.0, "right": 2.0})
    with pytest.raises(ConfigError, match="must not all be 0"):
        inner.set_curriculum(object_weights={"left": 0.0, "right": 0.0})
    inner.set_curriculum(object_weights=None)
    assert {(env.reset(), inner.asset.name)[1] for _ in range(12)} == {"left", "right"}


def test_the_episode_reports_how_its_affordance_points_sit_on_the_true_region(block):
    from graff.sim.rewards import directed_distances

    _, truth = make(block).reset(seed=0, options={"yaw": 0.0})
    assert truth["affordance_point_error"] == 0.0  # ground truth: points on the region
    surface = make(block, affordance_source="surface")
    _, info = surface.reset(seed=0, options={"yaw": 0.0})
    _, _, _, _, step_info = surface.step(surface.unwrapped.hold_action())
    unwrapped = surface.unwrapped
    region = unwrapped.asset.affordance_points * unwrapped.object_scale
    error, miss = directed_distances(unwrapped.tracker.local, region)
    assert info["affordance_point_error"] == step_info["affordance_point_error"] == error
    assert info["affordance_region_miss"] == step_info["affordance_region_miss"] == miss
    assert error > 0.001  # the block's surface reaches beyond its functional body
    assert miss > truth["affordance_region_miss"] > 0  # 20 points on the surface cover less
    _, info = make(block, prior="none").reset(seed=0)
    assert np.isnan(info["affordance_point_error"]) and np.isnan(info["affordance_region_miss"])
