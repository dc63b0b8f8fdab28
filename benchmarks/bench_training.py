"""Env steps/s during PPO training against the env's own steps/s with the same workers.

    MUJOCO_GL=egl python benchmarks/bench_training.py [--preset cpu] [--obs proprio distances]

Prints both rates and the learning overhead ``1 - training_rate / env_rate`` (target: at
most 40 %). Both use the same vectorised envs (subprocesses) and the same random actions
path; training adds PPO's forward passes during collection and its updates.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
from stable_baselines3 import PPO

from graff.policy.config import TrainConfig
from graff.policy.network import POLICY_KWARGS
from graff.policy.train import make_vec_env, normalize_observations


def vec_env_rate(config: TrainConfig, steps: int) -> float:
    """Steps/s of the vectorised envs alone, with random actions."""
    venv = make_vec_env(config)
    venv.reset()
    rng = np.random.default_rng(0)
    n = venv.num_envs
    actions = rng.uniform(-1, 1, (64, n, venv.action_space.shape[0])).astype(np.float32)
    for i in range(20):
        venv.step(actions[i % 64])
    start = time.perf_counter()
    for i in range(steps // n):
        venv.step(actions[i % 64])
    rate = (steps // n) * n / (time.perf_counter() - start)
    venv.close()
    return rate


def training_rate(config: TrainConfig, updates: int) -> float:
    """Steps/s of ``PPO.learn`` (collection + updates), after one warm-up update."""
    ppo = config.ppo
    venv = normalize_observations(make_vec_env(config), config)
    with tempfile.TemporaryDirectory():
        model = PPO(
            "MultiInputPolicy",
            venv,
            n_steps=ppo.n_steps,
            batch_size=ppo.batch_size,
            n_epochs=ppo.n_epochs,
            learning_rate=ppo.learning_rate,
            ent_coef=ppo.ent_coef,
            policy_kwargs=POLICY_KWARGS,
            device=ppo.device,
            seed=0,
        )
        per_update = ppo.n_steps * venv.num_envs
        model.learn(per_update)
        start = time.perf_counter()
        model.learn(per_update * updates, reset_num_timesteps=False)
        rate = per_update * updates / (time.perf_counter() - start)
    venv.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--obs", nargs="+", default=["proprio", "distances"])
    parser.add_argument("--object", default="mug")
    parser.add_argument("--updates", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    config = TrainConfig.from_preset(args.preset, objects=(args.object,), obs=tuple(args.obs))
    per_update = config.ppo.n_steps * config.ppo.n_envs
    env = vec_env_rate(config, per_update)
    train = training_rate(config, args.updates)
    result = {
        "preset": args.preset,
        "obs": args.obs,
        "workers": config.ppo.n_envs,
        "env_steps_per_s": env,
        "training_steps_per_s": train,
        "learning_overhead": 1 - train / env,
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"workers: {config.ppo.n_envs}, obs: {' '.join(args.obs)}, preset: {args.preset}")
    print(f"vectorised env alone : {env:8.0f} steps/s")
    print(f"PPO training         : {train:8.0f} steps/s")
    print(f"learning overhead    : {100 * (1 - train / env):5.1f} %  (target <= 40 %)")


if __name__ == "__main__":
    main()
