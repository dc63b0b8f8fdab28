"""``graff bench``: graff's speed against anchors measured in the same run, as ratios.

Two benchmarks, each with its anchors:

* ``env``: ``graff/Grasp-v0`` steps/s with state and with image observations against raw
  ``mj_step`` x frame skip on the env's own model, and gymnasium-robotics'
  ``AdroitHandRelocate-v1`` against its own raw physics (the same kind of overhead, for
  reference). Targets: state env / raw physics >= 0.87 (at most 15 % overhead); image cost
  per step at most one RGB-D render pass + 1 ms.
* ``training``: env steps/s during PPO (graff's training path: same vectorised envs,
  normaliser, network and torch threads) against the vectorised envs alone with the same
  workers. Target: learning overhead ``1 - training / env`` at most 40 %.

Absolute rates depend on the machine and on whatever else runs on it; the ratios are what
to compare. ``benchmarks/`` holds thin scripts calling this module.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

BENCHMARKS = ("env", "training")
STATE_OBS = ("proprio", "distances")


# ---------------------------------------------------------------------- env
def _rate(fn, steps: int) -> float:
    start = time.perf_counter()
    fn(steps)
    return steps / (time.perf_counter() - start)


def raw_physics_rate(model: mujoco.MjModel, frame_skip: int, steps: int) -> float:
    """Env steps per second of bare ``mj_step`` (``frame_skip`` substeps), constant controls."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)

    def run(n: int) -> None:
        for _ in range(n):
            mujoco.mj_step(model, data, nstep=frame_skip)

    run(50)
    return _rate(run, steps)


def env_rate(env: gym.Env, steps: int, seed: int = 0) -> float:
    """Steps per second of ``env.step`` with random actions (resets included)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(256)]

    def run(n: int) -> None:
        for i in range(n):
            _, _, terminated, truncated, _ = env.step(actions[i % len(actions)])
            if terminated or truncated:
                env.reset()

    run(50)
    return _rate(run, steps)


def render_pass_ms(env: gym.Env, repeats: int = 200) -> float:
    """Milliseconds of one egocentric RGB-D render pass."""
    unwrapped = env.unwrapped
    unwrapped.render_egocentric()
    start = time.perf_counter()
    for _ in range(repeats):
        unwrapped.render_egocentric()
    return 1000 * (time.perf_counter() - start) / repeats


def env_benchmark(steps: int = 2000, object_name: str = "mug") -> dict[str, Any]:
    """The env against raw physics and against AdroitHandRelocate-v1 (see module docstring)."""
    import graff  # noqa: F401  (registers graff/Grasp-v0)

    state_env = gym.make("graff/Grasp-v0", object=object_name, obs=STATE_OBS)
    image_env = gym.make("graff/Grasp-v0", object=object_name, obs=("image", *STATE_OBS))
    frame_skip = state_env.unwrapped.frame_skip
    raw = raw_physics_rate(state_env.unwrapped.model, frame_skip, steps)
    state = env_rate(state_env, steps)
    image = env_rate(image_env, max(200, steps // 10))
    render_ms = render_pass_ms(image_env)
    state_env.close()
    image_env.close()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import gymnasium_robotics  # noqa: F401  (registers the Adroit envs)

        adroit = gym.make("AdroitHandRelocate-v1")
    adroit_raw = raw_physics_rate(adroit.unwrapped.model, adroit.unwrapped.frame_skip, steps)
    adroit_env = env_rate(adroit, steps)
    adroit.close()
    return {
        "object": object_name,
        "frame_skip": frame_skip,
        "raw_physics_steps_per_s": raw,
        "env_state_steps_per_s": state,
        "env_image_steps_per_s": image,
        "rgbd_render_pass_ms": render_ms,
        "adroit_relocate_raw_steps_per_s": adroit_raw,
        "adroit_relocate_env_steps_per_s": adroit_env,
        "ratio_state_vs_raw": state / raw,
        "ratio_adroit_env_vs_its_raw": adroit_env / adroit_raw,
        "ratio_state_vs_adroit_env": state / adroit_env,
        "image_overhead_ms_beyond_render": 1000 / image - 1000 / state - render_ms,
    }


def format_env(r: dict[str, Any]) -> str:
    return "\n".join(
        [
            f"(a) raw mj_step x{r['frame_skip']} on the env's model : "
            f"{r['raw_physics_steps_per_s']:9.0f} steps/s",
            f"(b) graff/Grasp-v0, state observations       : "
            f"{r['env_state_steps_per_s']:9.0f} steps/s",
            f"(c) graff/Grasp-v0, image observations       : "
            f"{r['env_image_steps_per_s']:9.0f} steps/s",
            f"    one egocentric RGB-D render pass         : {r['rgbd_render_pass_ms']:9.2f} ms",
            f"(d) AdroitHandRelocate-v1                    : "
            f"{r['adroit_relocate_env_steps_per_s']:9.0f} steps/s",
            f"    its raw physics                          : "
            f"{r['adroit_relocate_raw_steps_per_s']:9.0f} steps/s",
            f"ratio (b)/(a)           : {r['ratio_state_vs_raw']:.2f}  (target >= 0.87; "
            f"Adroit's own (d)/raw: {r['ratio_adroit_env_vs_its_raw']:.2f})",
            f"ratio (b)/(d)           : {r['ratio_state_vs_adroit_env']:.2f}  (graff's env has "
            "a table, an object and 20 more contacts to resolve)",
            f"image cost beyond render: {r['image_overhead_ms_beyond_render']:.2f} ms/step "
            "(target <= 1 ms)",
        ]
    )


# ----------------------------------------------------------------- training
def training_benchmark(
    preset: str = "cpu",
    obs: tuple[str, ...] = STATE_OBS,
    object_name: str = "mug",
    updates: int = 2,
) -> dict[str, Any]:
    """Env steps/s inside PPO against the vectorised envs alone, same workers."""
    import torch
    from stable_baselines3 import PPO

    from graff.policy.config import TrainConfig
    from graff.policy.train import make_vec_env, normalize_observations, ppo_kwargs

    config = TrainConfig.from_preset(preset, objects=(object_name,), obs=tuple(obs))
    per_update = config.ppo.n_steps * config.ppo.n_envs

    venv = make_vec_env(config)
    venv.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (64, venv.num_envs, venv.action_space.shape[0]))
    for i in range(20):
        venv.step(actions[i % 64].astype(np.float32))
    start = time.perf_counter()
    rounds = per_update // venv.num_envs
    for i in range(rounds):
        venv.step(actions[i % 64].astype(np.float32))
    env_rate_ = rounds * venv.num_envs / (time.perf_counter() - start)
    venv.close()

    venv = normalize_observations(make_vec_env(config), config)
    with tempfile.TemporaryDirectory():
        torch.set_num_threads(config.ppo.torch_threads)
        model = PPO("MultiInputPolicy", venv, **ppo_kwargs(config, run=None))
        model.learn(per_update)  # warm-up update
        start = time.perf_counter()
        model.learn(per_update * updates, reset_num_timesteps=False)
        train_rate = per_update * updates / (time.perf_counter() - start)
    venv.close()
    return {
        "preset": preset,
        "obs": list(obs),
        "object": object_name,
        "workers": config.ppo.n_envs,
        "torch_threads": torch.get_num_threads(),
        "env_steps_per_s": env_rate_,
        "training_steps_per_s": train_rate,
        "learning_overhead": 1 - train_rate / env_rate_,
    }


def format_training(r: dict[str, Any]) -> str:
    return "\n".join(
        [
            f"workers: {r['workers']}, obs: {' '.join(r['obs'])}, preset: {r['preset']}",
            f"vectorised env alone : {r['env_steps_per_s']:8.0f} steps/s",
            f"PPO training         : {r['training_steps_per_s']:8.0f} steps/s",
            f"learning overhead    : {100 * r['learning_overhead']:5.1f} %  (target <= 40 %)",
        ]
    )


# ---------------------------------------------------------------------- CLI
def run(
    which: tuple[str, ...] = BENCHMARKS,
    steps: int = 2000,
    object_name: str = "mug",
    preset: str = "cpu",
) -> dict[str, Any]:
    """Run the chosen benchmarks; returns their results and the package versions."""
    from graff.io import versions

    unknown = set(which) - set(BENCHMARKS)
    if unknown:
        raise ValueError(
            f"unknown benchmark(s) {sorted(unknown)}; allowed: {', '.join(BENCHMARKS)}"
        )
    results: dict[str, Any] = {"versions": versions()}
    # Training first: torch's optimiser loads triton, which segfaults when it is first
    # imported after Mesa's EGL (the env benchmark's renderer) in the same process.
    if "training" in which:
        results["training"] = training_benchmark(preset, STATE_OBS, object_name)
    if "env" in which:
        results["env"] = env_benchmark(steps, object_name)
    return results


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``graff bench`` to the ``graff`` parser."""
    parser = subparsers.add_parser(
        "bench",
        help="performance benchmarks: ratios against raw MuJoCo, Adroit and the env alone",
        description="Env: graff/Grasp-v0 against raw mj_step on its own model and against "
        "AdroitHandRelocate-v1 (target: state obs >= 0.87 of raw physics; images <= one "
        "render pass + 1 ms). Training: env steps/s inside PPO against the vectorised envs "
        "alone (target: overhead <= 40 %). Ratios come from one run on one machine.",
    )
    parser.add_argument("--only", nargs="+", choices=BENCHMARKS, default=list(BENCHMARKS))
    parser.add_argument("--steps", type=int, default=2000, help="env steps per rate (2000)")
    parser.add_argument("--object", default="mug")
    parser.add_argument("--preset", default="cpu", help="PPO preset of the training benchmark")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", type=Path, metavar="FILE.json", help="also write them here")
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    from graff.io import write_json

    if args.steps < 100:
        raise ValueError(f"--steps must be >= 100, got {args.steps}")
    results = run(tuple(args.only), args.steps, args.object, args.preset)
    if args.out:
        write_json(args.out, results)
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    if "env" in results:
        print(format_env(results["env"]))
    if "training" in results:
        print(format_training(results["training"]))
    return 0
