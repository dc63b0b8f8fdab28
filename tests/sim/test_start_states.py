"""Start-state banks: exact restores, the share drawn at reset, and bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import graff  # noqa: F401
from graff.sim.config import ConfigError
from graff.sim.start_states import (
    StartStateBank,
    StartStateError,
    capture_state,
    task_signature,
)

STATE = ("proprio", "distances", "targets")


def test_a_banked_state_restores_exactly_and_steps_as_the_original(block, tmp_path):
    env = gym.make("graff/Grasp-v0", object=block, obs=STATE)
    base = env.unwrapped
    rng = np.random.default_rng(1)
    env.reset(seed=0, options={"yaw": 30.0})
    for _ in range(7):
        env.step(rng.uniform(-1, 1, 30).astype(np.float32))
    state, ctrl = capture_state(base.model, base.data), base.data.ctrl.copy()
    action = rng.uniform(-1, 1, 30).astype(np.float32)
    expected = env.step(action)[0]
    bank = StartStateBank(
        objects=np.array([base.asset.name]),
        yaws=np.array([30.0]),
        steps=np.array([7]),
        states=state[None],
        targets=ctrl[None],
        task=task_signature(base.config),
    )
    path = bank.save(tmp_path / "bank.npz")
    other = gym.make("graff/Grasp-v0", object=block, obs=STATE)
    other.unwrapped.set_curriculum(start_states=str(path), start_share=1.0)
    _, info = other.reset(seed=5)
    assert info["yaw"] == 30.0 and info["start_step"] == 7
    restored = other.unwrapped
    np.testing.assert_array_equal(capture_state(restored.model, restored.data), state)
    got = other.step(action)[0]
    for key in STATE:
        np.testing.assert_array_equal(got[key], expected[key])


def test_the_share_picks_banked_starts_and_evaluation_never_does(block, tmp_path, make_start_bank):
    env = gym.make("graff/Grasp-v0", object=block, obs=STATE)
    path = make_start_bank(tmp_path / "bank.npz", object=block, obs=STATE)
    env.unwrapped.set_curriculum(start_states=str(path), start_share=0.5)
    starts = [env.reset(seed=s)[1]["start_step"] for s in range(40)]
    banked = sum(s >= 0 for s in starts)
    assert 8 < banked < 32 and set(starts) - {-1} <= {3, 6, 9, 12}
    assert env.reset(seed=0, options={"yaw": 10.0})[1]["start_step"] == -1  # the protocol
    env.unwrapped.set_curriculum(start_share=0.0)
    assert all(env.reset(seed=s)[1]["start_step"] == -1 for s in range(10))


def test_runs_without_a_bank_draw_the_same_starts_as_before(block, tmp_path, make_start_bank):
    plain = gym.make("graff/Grasp-v0", object=block, obs=STATE)
    banked = gym.make("graff/Grasp-v0", object=block, obs=STATE)
    path = make_start_bank(tmp_path / "bank.npz", object=block, obs=STATE)
    banked.unwrapped.set_curriculum(start_states=str(path), start_share=0.0)
    for seed in range(5):
        assert plain.reset(seed=seed)[1]["yaw"] == banked.reset(seed=seed)[1]["yaw"]


def test_bad_banks_and_shares_fail_with_one_line(block, tmp_path, make_start_bank):
    env = gym.make("graff/Grasp-v0", object=block, obs=STATE)
    path = make_start_bank(tmp_path / "bank.npz", object=block, obs=STATE)
    mug = gym.make("graff/Grasp-v0", object="mug", obs=STATE)
    with pytest.raises(StartStateError, match="has no states of mug"):
        mug.unwrapped.set_curriculum(start_states=str(path))
    other_task = gym.make("graff/Grasp-v0", object=block, obs=STATE, physics="paper")
    with pytest.raises(StartStateError, match="other task options: physics='fast'"):
        other_task.unwrapped.set_curriculum(start_states=str(path))
    for share in (-0.1, 1.5):
        with pytest.raises(StartStateError, match=r"share must be in \[0, 1\]"):
            env.unwrapped.set_curriculum(start_states=str(path), start_share=share)
    fresh = gym.make("graff/Grasp-v0", object=block, obs=STATE)
    with pytest.raises(StartStateError, match="needs a start-state bank"):
        fresh.unwrapped.set_curriculum(start_share=0.3)
    with pytest.raises(StartStateError, match="no such start-state bank"):
        fresh.unwrapped.set_curriculum(start_states=str(tmp_path / "missing.npz"))
    (tmp_path / "junk.npz").write_bytes(b"not a bank")
    with pytest.raises(StartStateError, match="not a start-state bank"):
        fresh.unwrapped.set_curriculum(start_states=str(tmp_path / "junk.npz"))
    assert issubclass(StartStateError, ConfigError)


def test_a_bank_round_trips_through_its_file(block, tmp_path, make_start_bank):
    path = make_start_bank(tmp_path / "bank.npz", object=block, obs=STATE)
    bank = StartStateBank.load(path)
    loaded = StartStateBank.load(bank.save(tmp_path / "copy.npz"))
    assert loaded.digest == bank.digest and len(loaded) == 4
    np.testing.assert_array_equal(loaded.states, bank.states)
