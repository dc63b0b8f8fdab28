"""WorkerPoolVecEnv and ThreadedVecEnv: several envs per worker process or thread, with
SB3's vectorised semantics."""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from graff.policy.config import PPOConfig, TrainConfigError
from graff.policy.vec_env import ThreadedVecEnv, WorkerError, WorkerPoolVecEnv


class Counter(gym.Env):
    """Observation: [env id, step]; ends after ``3 + id`` steps; reward = action."""

    observation_space = gym.spaces.Dict(
        {"state": gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)}
    )
    action_space = gym.spaces.Box(-10.0, 10.0, (1,), np.float64)

    def __init__(self, env_id: int) -> None:
        self.env_id, self.t, self.label = env_id, 0, f"env{env_id}"

    def _obs(self) -> dict[str, np.ndarray]:
        return {"state": np.array([self.env_id, self.t], dtype=np.float64)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        if action[0] < -5:
            raise ValueError("the action is far too small")
        self.t += 1
        return self._obs(), float(action[0]), self.t >= 3 + self.env_id, False, {"t": self.t}

    def scaled(self, factor: float) -> float:
        return factor * self.env_id


def _fns(n: int):
    return [lambda i=i: Counter(i) for i in range(n)]


@pytest.fixture(params=["processes", "inline", "inline_one_env", "threads"])
def pool(request):
    if request.param in ("processes", "inline", "inline_one_env"):
        inline = request.param != "processes"
        envs = WorkerPoolVecEnv(
            _fns(5), n_workers=2, start_method="fork", inline=inline,
            inline_envs=1 if request.param == "inline_one_env" else None,
        )  # fmt: skip
    else:
        envs = ThreadedVecEnv(_fns(5), n_threads=2)
    yield envs
    envs.close()


def test_matches_dummy_vec_env_step_for_step(pool):
    reference = DummyVecEnv(_fns(5))
    assert np.array_equal(pool.reset()["state"], reference.reset()["state"])
    for step in range(8):
        actions = np.arange(5, dtype=np.float64)[:, None] + step
        obs, rewards, dones, infos = pool.step(actions)
        ref_obs, ref_rewards, ref_dones, ref_infos = reference.step(actions)
        assert np.array_equal(obs["state"], ref_obs["state"])
        assert np.array_equal(rewards, ref_rewards) and np.array_equal(dones, ref_dones)
        for info, ref_info in zip(infos, ref_infos, strict=True):
            assert info["t"] == ref_info["t"]
            if "terminal_observation" in ref_info:  # auto-reset keeps the final observation
                assert np.array_equal(
                    info["terminal_observation"]["state"], ref_info["terminal_observation"]["state"]
                )
    assert dones.dtype == bool and len(infos) == 5


def test_env_access_maps_indices_to_workers(pool):
    assert pool.get_attr("label") == [f"env{i}" for i in range(5)]
    assert pool.get_attr("label", indices=[1, 4]) == ["env1", "env4"]
    assert pool.env_method("scaled", 2.0, indices=[0, 3]) == [0.0, 6.0]
    pool.set_attr("label", "x", indices=[2])
    assert pool.get_attr("label") == ["env0", "env1", "x", "env3", "env4"]
    assert pool.env_is_wrapped(gym.Wrapper) == [False] * 5
    assert pool.has_attr("scaled") and not pool.has_attr("missing")


def test_an_env_error_reaches_the_caller_with_its_traceback(pool):
    pool.reset()
    actions = np.zeros((5, 1))
    actions[3] = -6.0
    error = WorkerError if isinstance(pool, WorkerPoolVecEnv) else ValueError
    with pytest.raises(error, match="the action is far too small"):
        pool.step(actions)


def _broken(i: int) -> gym.Env:
    if i == 3:
        raise ValueError("env 3 has no such object")
    return Counter(i)


@pytest.mark.parametrize("inline", [False, True])
def test_an_env_that_fails_to_build_is_reported_at_construction(inline):
    fns = [lambda i=i: _broken(i) for i in range(5)]  # env 3: the inline share with inline
    with pytest.raises(WorkerError, match="env 3 has no such object"):
        WorkerPoolVecEnv(fns, n_workers=2, start_method="fork", inline=inline)


def test_worker_count_is_checked():
    with pytest.raises(ValueError, match="n_workers must be between 1 and n_envs=2"):
        WorkerPoolVecEnv(_fns(2), n_workers=3)
    with pytest.raises(ValueError, match="n_threads must be between 1 and n_envs=2"):
        ThreadedVecEnv(_fns(2), n_threads=0)
    with pytest.raises(TrainConfigError, match="n_workers must be between 1 and n_envs=4"):
        PPOConfig(n_envs=4, n_workers=0)
    assert PPOConfig(n_envs=4, n_workers=3).workers == 3
    assert PPOConfig(n_envs=4).workers == min(4, os.cpu_count() or 1)  # one per core
    assert PPOConfig(n_envs=1).workers == 1


@pytest.mark.slow
def test_grouping_envs_into_workers_changes_no_result():
    from graff.policy.config import TrainConfig
    from graff.policy.train import make_vec_env

    actions = np.random.default_rng(0).uniform(-1, 1, (12, 3, 30)).astype(np.float32)
    runs = []
    for workers, parallel in ((1, "processes"), (2, "processes"), (2, "inline"), (2, "threads")):
        config = TrainConfig.from_preset(
            "smoke",
            obs=("proprio", "distances"),
            ppo_n_envs=3,
            ppo_n_workers=workers,
            ppo_parallel=parallel,
        )
        venv = make_vec_env(config)
        venv.seed(5)  # the workers reseed their shares exactly as one DummyVecEnv would
        observations = [venv.reset()]
        observations += [venv.step(step_actions)[0] for step_actions in actions]
        venv.close()
        runs.append(observations)
    for alone, *grouped in zip(*runs, strict=True):
        for key in alone:
            for other in grouped:
                np.testing.assert_array_equal(other[key], alone[key])


def test_threads_are_refused_for_envs_that_render():
    from graff.policy.config import TrainConfig

    with pytest.raises(TrainConfigError, match="cannot step envs that render"):
        TrainConfig.from_preset("cpu", obs=("image", "proprio"), ppo_parallel="threads")
    predicted = {"affordance_source": "predicted", "affordance_checkpoint": "model.pt"}
    with pytest.raises(TrainConfigError, match="cannot step envs that render"):
        TrainConfig.from_preset("cpu", env=predicted, ppo_parallel="threads")
    with pytest.raises(TrainConfigError, match="unknown parallel 'gpu'"):
        PPOConfig(parallel="gpu")
    with pytest.raises(TrainConfigError, match="update_threads must be a positive integer"):
        PPOConfig(update_threads=0)
    assert TrainConfig.from_preset("cpu", obs=("image", "proprio")).ppo.parallel == "inline"
    assert TrainConfig.from_preset("paper").ppo.parallel == "processes"  # the old default
    assert PPOConfig(torch_threads=3).learner_update_threads == 3
    assert PPOConfig(torch_threads=1, update_threads=2).learner_update_threads == 2


def test_an_inline_share_of_a_chosen_size():
    envs = WorkerPoolVecEnv(_fns(5), n_workers=2, start_method="fork", inline=True, inline_envs=1)
    assert [list(share) for share in envs._shares] == [[0, 1, 2, 3], [4]]
    envs.close()
    with pytest.raises(ValueError, match="inline_envs"):
        WorkerPoolVecEnv(_fns(5), n_workers=2, inline=True, inline_envs=5)
    with pytest.raises(TrainConfigError, match="inline_envs"):
        PPOConfig(parallel="processes", inline_envs=4)
