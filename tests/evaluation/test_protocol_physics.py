"""The three metrics on scripted physical cases: the expert grasps, then something goes wrong.

Each case runs real episodes through :func:`graff.evaluation.protocol.run_episode`, so the
metrics are checked on the simulation they will judge, not only on hand-made flag lists.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from graff.baselines.expert import ScriptedExpert
from graff.evaluation.protocol import EvalConfig, run_episode
from graff.evaluation.stability import stability_test
from graff.objects.asset import ObjectAsset
from graff.objects.parts import Part, assemble, box, place
from graff.sim.affordance_points import farthest_point_sampling

STATE_OBS = ("proprio", "distances")


def make_dumbbell() -> ObjectAsset:
    """Two 5 x 5 x 8 cm blocks 20 cm apart on a thin bar; only the left (-x) one is held."""
    parts = [
        Part("grip", place(box([0.05, 0.05, 0.08]), [-0.1, 0.0, 0.0]), functional=True),
        Part("bar", place(box([0.15, 0.02, 0.02]), [0.0, 0.0, -0.03])),
        Part("end", place(box([0.05, 0.05, 0.08]), [0.1, 0.0, 0.0])),
    ]
    return assemble("dumbbell", "dumbbell", "seen", parts, contact=lambda v, f: f.astype(float))


class WrongEndSource:
    """An affordance source that points at the dumbbell's non-functional (+x) block."""

    def points_at_reset(self, env) -> np.ndarray:
        vertices = np.asarray(env.asset.visual.vertices)
        far_end = vertices[vertices[:, 0] > 0.07]
        return far_end[farthest_point_sampling(far_end, 20)] * env.object_scale


class InfoRecorder(gym.Wrapper):
    """Keeps the last step's info so a scripted policy can react to it."""

    def reset(self, **kwargs):
        obs, self.last_info = self.env.reset(**kwargs)
        return obs, self.last_info

    def step(self, action):
        obs, reward, terminated, truncated, self.last_info = self.env.step(action)
        return obs, reward, terminated, truncated, self.last_info


class DropAfterHeld:
    """The expert, until the object has been held for ``steps`` steps; then the hand opens."""

    def __init__(self, env: InfoRecorder, steps: int) -> None:
        self.env, self.steps = env, steps
        self.expert = ScriptedExpert(env)

    def reset(self) -> None:
        self.expert.reset()
        self.held = 0

    def act(self, obs):
        self.held = self.held + 1 if self.env.last_info["held"] else self.held
        action = self.expert.act(obs)
        if self.held >= self.steps:
            base = self.env.unwrapped
            ctrl = base.data.ctrl.copy()
            names = [base.model.actuator(j).name for j in range(base.model.nu)]
            hand = [j for j, name in enumerate(names) if not name.startswith(("A_AR", "A_WR"))]
            ctrl[hand] = 0.0  # fingers and thumb straight: the object falls out
            action = base.action_for_ctrl(ctrl)
        return action


@pytest.fixture
def block_env(block):
    env = InfoRecorder(gym.make("graff/Grasp-v0", object=block, obs=STATE_OBS))
    yield env
    env.close()


def test_a_held_object_passes_success_and_stability(block_env):
    outcome = run_episode(
        block_env, ScriptedExpert(block_env), seed=0, yaw=0.0, config=EvalConfig()
    )
    assert outcome.success and outcome.stable and outcome.functional
    assert outcome.held_steps >= 50


def test_an_object_dropped_after_30_held_steps_fails_success(block_env):
    policy = DropAfterHeld(block_env, steps=30)
    outcome = run_episode(block_env, policy, seed=0, yaw=0.0, config=EvalConfig())
    assert policy.held >= 30, "the expert never held the object: the case did not happen"
    assert not outcome.success and not outcome.stable and not outcome.functional
    assert outcome.held_steps == 0
    assert outcome.total_held_steps >= 30  # progress short of success is still counted


def test_a_force_that_knocks_the_object_out_fails_stability(block_env):
    outcome = run_episode(
        block_env, ScriptedExpert(block_env), seed=0, yaw=0.0, config=EvalConfig(stability=False)
    )
    assert outcome.success
    state = block_env.unwrapped.data.qpos.copy()
    assert stability_test(block_env, force=1.0, steps=50)
    assert not stability_test(block_env, force=60.0, steps=50)
    # The test restores the state it started from.
    np.testing.assert_array_equal(block_env.unwrapped.data.qpos, state)


def test_a_grasp_on_the_non_functional_part_fails_functionality():
    dumbbell = make_dumbbell()
    config = EvalConfig()
    outcomes = {}
    for label, source in (("functional", None), ("wrong end", WrongEndSource())):
        env = gym.make(
            "graff/Grasp-v0", object=dumbbell, obs=STATE_OBS, mass=0.3, affordance_source=source
        )
        yaw = 0.0 if source is None else 180.0
        outcomes[label] = run_episode(env, ScriptedExpert(env), seed=0, yaw=yaw, config=config)
        env.close()
    right, wrong = outcomes["functional"], outcomes["wrong end"]
    assert right.success and right.functional
    assert wrong.success, "the expert must hold the wrong end for this case to mean anything"
    assert not wrong.functional
    assert wrong.affordance_distance > 2 * config.functional_threshold
