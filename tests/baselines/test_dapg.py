"""DAPG: the scheduled demo term in the loss, behaviour cloning, runs like graff train's."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv

from graff.baselines.dapg import (
    DAPG,
    DEMO_OBS_NOISE,
    BCConfig,
    DAPGConfig,
    DemoData,
    behaviour_cloning,
    train_dapg,
)
from graff.baselines.demos import DemoMismatchError, load_demos
from graff.cli import main
from graff.policy.agent import TrainedPolicy
from graff.policy.config import TrainConfig

LAMBDA0, LAMBDA1 = 0.3, 0.5


class PointEnv(gym.Env):
    """A tiny env with GRAFF's observation layout: 4 proprio floats, 2 actions, 8 steps."""

    observation_space = spaces.Dict({"proprio": spaces.Box(-1, 1, (4,), dtype=np.float32)})
    action_space = spaces.Box(-1, 1, (2,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        self._t += 1
        reward = -float(np.sum(np.square(action)))
        return self._obs(), reward, False, self._t >= 8, {}

    def _obs(self):
        return {"proprio": self.np_random.uniform(-1, 1, 4).astype(np.float32)}


def _demo_data(n: int = 32, seed: int = 0, obs_noise: float = 0.0) -> DemoData:
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
    actions = np.tanh(obs[:, :2] + obs[:, 2:]).astype(np.float32)  # a learnable expert
    return DemoData({"proprio": obs}, actions, obs_noise)


def _model(scale_by_advantage: bool = False) -> DAPG:
    venv = DummyVecEnv([PointEnv])
    dapg = DAPGConfig(LAMBDA0, LAMBDA1, demo_batch_size=16, scale_by_advantage=scale_by_advantage)
    model = DAPG(
        "MultiInputPolicy",
        venv,
        demos=_demo_data(),
        dapg=dapg,
        n_steps=16,
        batch_size=8,
        n_epochs=2,
        policy_kwargs={"net_arch": [16]},
        seed=0,
        device="cpu",
    )
    model.set_logger(Logger(folder=None, output_formats=[]))  # no SB3-* folder in /tmp
    return model


def _gaussian_nll(model: DAPG, batch) -> float:
    """-mean log N(a; mu(s), sigma), written out rather than taken from SB3."""
    observations, actions = batch
    with th.no_grad():
        obs = model.policy.obs_to_tensor(observations)[0]
        dist = model.policy.get_distribution(obs).distribution
        mu, sigma = dist.mean.numpy(), dist.stddev.numpy()
    log_prob = -0.5 * ((actions - mu) / sigma) ** 2 - np.log(sigma) - 0.5 * math.log(2 * math.pi)
    return float(-log_prob.sum(axis=1).mean())


def test_weight_follows_the_schedule():
    config = DAPGConfig(lambda0=LAMBDA0, lambda1=LAMBDA1)
    assert [config.weight(k) for k in range(3)] == pytest.approx([0.3, 0.15, 0.075])
    assert config.weight(2, advantage_scale=4.0) == pytest.approx(0.3)
    assert DAPGConfig(LAMBDA0, LAMBDA1, scale_by_advantage=False).weight(2, 4.0) == 0.075


@pytest.mark.parametrize("scale_by_advantage", [False, True])
def test_loss_carries_the_demo_term_with_the_scheduled_weight(scale_by_advantage):
    model = _model(scale_by_advantage)
    model.learn(16)  # fills the rollout buffer
    rollout = next(model.rollout_buffer.get(8))
    demos = model.sample_demos()
    advantages = rollout.advantages
    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    scale = advantages.abs().max().item() if scale_by_advantage else 1.0
    nll = _gaussian_nll(model, demos)
    with th.no_grad():
        ppo_only, _ = model.minibatch_loss(rollout, 0.2, 0, None)
        for k in (0, 3):
            loss, terms = model.minibatch_loss(rollout, 0.2, k, demos)
            weight = LAMBDA0 * LAMBDA1**k * scale
            assert terms["demo_weight"] == pytest.approx(weight)
            assert terms["demo_nll"] == pytest.approx(nll, rel=1e-5)
            assert (loss - ppo_only).item() == pytest.approx(weight * nll, rel=1e-4)


def test_training_decays_the_weight_per_iteration(monkeypatch):
    model = _model()
    seen: list[tuple[int, float]] = []
    original = model.minibatch_loss

    def spy(rollout, clip_range, iteration, demos):
        loss, terms = original(rollout, clip_range, iteration, demos)
        seen.append((iteration, terms["demo_weight"]))
        return loss, terms

    monkeypatch.setattr(model, "minibatch_loss", spy)
    model.learn(48)  # three rollouts of 16 steps: iterations 0, 1, 2
    per_update = 2 * 16 // 8  # n_epochs x minibatches
    assert [k for k, _ in seen] == [0] * per_update + [1] * per_update + [2] * per_update
    assert [w for _, w in seen[::per_update]] == pytest.approx([0.3, 0.15, 0.075])


@pytest.mark.parametrize("obs_noise", [0.0, 0.05])
def test_behaviour_cloning_fits_the_demos(obs_noise):
    model = _model()
    data = _demo_data(256, obs_noise=obs_noise)
    config = BCConfig(epochs=40, batch_size=64, learning_rate=3e-3)
    history = behaviour_cloning(model.policy, data, config, seed=0)
    assert len(history) == 40 and history[-1] < history[0] - 1.0
    observations, actions = data.observations, data.actions
    predicted, _ = model.policy.predict(observations, deterministic=True)
    assert np.mean((predicted - actions) ** 2) < 0.1 * np.mean(actions**2)


def test_demo_batches_carry_the_observation_noise():
    data = _demo_data(8, obs_noise=0.1)
    indices = np.arange(8)[::-1]
    observations, actions = data.batch(indices, np.random.default_rng(0))
    np.testing.assert_array_equal(actions, data.actions[indices])
    noise = observations["proprio"] - data.observations["proprio"][indices]
    assert observations["proprio"].dtype == np.float32 and 0.05 < noise.std() < 0.2
    clean, _ = _demo_data(8).batch(indices, np.random.default_rng(0))
    np.testing.assert_array_equal(clean["proprio"], data.observations["proprio"][indices])


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demos") / "cup.h5"
    args = ["demos", "record", "--objects", "cup", "--per-object", "1", "--out", str(out)]
    assert main(args) == 0
    return out


def _config(**overrides) -> TrainConfig:
    values = {
        "objects": ("cup",),
        "obs": ("proprio", "distances"),
        "ppo_n_envs": 1,
        "ppo_n_steps": 32,
        "ppo_n_minibatches": 2,
        "ppo_total_steps": 32,
        "ppo_checkpoint_every": 32,
        **overrides,
    }
    return TrainConfig.from_preset("smoke", **values)


def test_run_is_evaluated_like_a_graff_train_run(demo_file, tmp_path, capsys):
    run = tmp_path / "run"
    args = ["dapg", "train", "--demos", str(demo_file), "--object", "cup", "--out", str(run)]
    options = ["--preset", "smoke", "--n-envs", "1", "--steps", "64", "--bc-epochs", "2"]
    assert main([*args, *options, "--lambda1", "0.5", "--no-progress"]) == 0
    assert "policy saved to" in capsys.readouterr().out
    assert (run / "model.zip").is_file() and (run / "normalizer.pkl").is_file()
    meta = json.loads((run / "config.json").read_text())
    assert meta["method"] == "dapg" and meta["demos"]["pairs"] == 200
    assert meta["bc"] == {**asdict(BCConfig()), "epochs": 2}
    assert meta["demos"]["obs_noise"] == DEMO_OBS_NOISE
    assert meta["dapg"] == {**asdict(DAPGConfig()), "lambda1": 0.5}
    assert meta["train"]["obs"] == ["proprio", "distances"]
    assert meta["train"]["ppo"]["total_steps"] == 64
    assert len((run / "bc.csv").read_text().splitlines()) == 3
    policy = TrainedPolicy(run)
    assert policy.env_options["prior"] == "graff"
    assert main(["evaluate", str(run), "--episodes", "1", "--json", "--no-progress"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["per_object"]["cup"]["episodes"] == 1


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"obs": ("proprio",)}, r"streams \['distances'\] are not in the env"),
        ({"objects": ("mug",)}, r"no demonstrations of \['mug'\]"),
        ({"prior": "none"}, "recorded with prior"),
    ],
)
def test_mismatched_demos_are_refused_before_a_run_starts(demo_file, tmp_path, overrides, message):
    with pytest.raises(DemoMismatchError, match=message):
        train_dapg(load_demos(demo_file), _config(**overrides), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_with_lambda0_zero_a_dapg_update_is_a_ppo_update():
    from stable_baselines3 import PPO

    def learn(cls, **extra):
        venv = DummyVecEnv([PointEnv])
        model = cls(
            "MultiInputPolicy", venv, n_steps=16, batch_size=8, n_epochs=2,
            policy_kwargs={"net_arch": [16]}, seed=0, device="cpu", **extra,
        )  # fmt: skip
        model.set_logger(Logger(folder=None, output_formats=[]))
        model.learn(total_timesteps=16)  # one rollout, one train() call
        return [p.detach().clone() for p in model.policy.parameters()]

    dapg = learn(DAPG, demos=_demo_data(), dapg=DAPGConfig(0.0, LAMBDA1, demo_batch_size=16))
    ppo = learn(PPO)
    assert len(dapg) == len(ppo)
    for mine, theirs in zip(dapg, ppo, strict=True):
        th.testing.assert_close(mine, theirs)
