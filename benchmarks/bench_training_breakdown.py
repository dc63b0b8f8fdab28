"""Where one PPO update's wall time goes, on the old and the new training path.

For each path (envs in worker processes with a one-thread update; envs on threads of the
learner's process with a two-thread update), over a few updates of the ``cpu`` preset on
the mug: seconds per update collecting the rollout, of which stepping the vectorised envs,
and in the update itself. Also, for one process stepping the 16 envs in turn, the share of
an env step spent inside ``mj_step`` (what threads can run in parallel) and the rest
(Python that takes turns under the GIL).

python benchmarks/bench_training_breakdown.py --out results/training_breakdown.json
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import mujoco
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv

import graff.sim.grasp_env as grasp_env
from graff.bench import BASELINE_PATH
from graff.io import command_line, versions, write_json
from graff.policy.config import TrainConfig, env_options
from graff.policy.train import (
    UpdateThreads,
    make_env_fn,
    make_vec_env,
    normalize_observations,
    ppo_kwargs,
)
from graff.sim.config import STATE_OBS


def update_breakdown(config: TrainConfig, updates: int) -> dict[str, float]:
    """Seconds per PPO update: collecting (stepping the envs within it), updating."""
    torch.set_num_threads(config.ppo.torch_threads)
    venv = normalize_observations(make_vec_env(config), config)
    model = PPO("MultiInputPolicy", venv, **ppo_kwargs(config, run=None))
    model.set_logger(Logger(folder=None, output_formats=[]))
    seconds = {"collect": 0.0, "env_step": 0.0, "update": 0.0}

    def timed(name: str, function: Any) -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            result = function(*args, **kwargs)
            seconds[name] += time.perf_counter() - start
            return result

        return wrapper

    venv.step = timed("env_step", venv.step)  # type: ignore[method-assign]
    model.collect_rollouts = timed("collect", model.collect_rollouts)  # type: ignore[method-assign]
    model.train = timed("update", model.train)  # type: ignore[method-assign]
    threads = UpdateThreads(config.ppo.torch_threads, config.ppo.learner_update_threads)
    per_update = config.ppo.n_envs * config.ppo.n_steps
    model.learn(per_update, callback=threads)  # warm-up
    seconds = dict.fromkeys(seconds, 0.0)
    start = time.perf_counter()
    model.learn(updates * per_update, callback=threads, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    venv.close()
    result = {name: value / updates for name, value in seconds.items()}
    return {**result, "wall": wall / updates, "steps_per_s": updates * per_update / wall}


def physics_share(config: TrainConfig, vector_steps: int = 200) -> dict[str, float]:
    """Milliseconds per env step in and outside ``mj_step``, 16 envs stepped in turn."""
    fns = [make_env_fn(env_options(config), rank, config.seed) for rank in range(16)]
    venv = DummyVecEnv(fns)
    venv.reset()
    rng = np.random.default_rng(0)
    actions = np.clip(rng.normal(0, np.exp(config.ppo.log_std_init), (64, 16, 30)), -1, 1)
    inside = [0.0]
    step = mujoco.mj_step

    class Timed:
        def __getattr__(self, name: str) -> Any:
            return getattr(mujoco, name)

        @staticmethod
        def mj_step(*args: Any, **kwargs: Any) -> None:
            start = time.perf_counter()
            step(*args, **kwargs)
            inside[0] += time.perf_counter() - start

    for i in range(20):
        venv.step(actions[i % 64])
    grasp_env.mujoco = Timed()  # type: ignore[assignment]
    try:
        start = time.perf_counter()
        for i in range(vector_steps):
            venv.step(actions[i % 64])
        wall = time.perf_counter() - start
    finally:
        grasp_env.mujoco = mujoco
        venv.close()
    n = 16 * vector_steps
    return {
        "ms_per_env_step": 1000 * wall / n,
        "ms_in_mj_step": 1000 * inside[0] / n,
        "ms_outside_mj_step": 1000 * (wall - inside[0]) / n,
        "mj_step_share": inside[0] / wall,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=3)
    parser.add_argument("--out", help="write the results here (.json)")
    args = parser.parse_args(argv)
    config = TrainConfig.from_preset("cpu", objects=("mug",), obs=STATE_OBS)
    results = {
        "command": command_line(),
        "versions": versions(),
        "updates": args.updates,
        "steps_per_update": config.ppo.n_envs * config.ppo.n_steps,
        "baseline_path": update_breakdown(config.with_ppo(**BASELINE_PATH), args.updates),
        "cpu_preset_path": update_breakdown(config, args.updates),
        "serial_env_step": physics_share(config),
    }
    for name in ("baseline_path", "cpu_preset_path"):
        row = results[name]
        print(
            f"{name:16s}: {row['steps_per_s']:6.0f} steps/s; per update {row['wall']:.2f} s = "
            f"collect {row['collect']:.2f} s (envs {row['env_step']:.2f} s) + "
            f"update {row['update']:.2f} s"
        )
    serial = results["serial_env_step"]
    print(
        f"one env step, 16 envs in turn: {serial['ms_per_env_step']:.3f} ms, of which "
        f"mj_step {serial['ms_in_mj_step']:.3f} ms ({100 * serial['mj_step_share']:.0f} %)"
    )
    if args.out:
        write_json(args.out, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
