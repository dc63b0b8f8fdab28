"""Steps per second of graff/Grasp-v0 against raw MuJoCo and gymnasium-robotics' Adroit env.

Prints, from one run on one machine:
  (a) raw ``mj_step`` x frame skip on the env's own model,
  (b) the env with state observations (proprio + distances),
  (c) the env with image observations (RGB-D + affordance channel),
  (d) gymnasium-robotics' ``AdroitHandRelocate-v1``, and its own raw physics rate,
and the ratios. Targets: (b)/(a) >= 0.87 (at most 15 % overhead); image cost per step at most
one RGB-D render pass + 1 ms.

    MUJOCO_GL=egl python benchmarks/bench_env.py [--steps 2000] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco

import graff  # noqa: F401  (registers graff/Grasp-v0)


def _rate(fn, steps: int) -> float:
    start = time.perf_counter()
    fn(steps)
    return steps / (time.perf_counter() - start)


def raw_physics_rate(model: mujoco.MjModel, frame_skip: int, steps: int) -> float:
    """Env-steps per second of bare ``mj_step`` with constant controls."""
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--object", default="mug")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args()

    state_env = gym.make("graff/Grasp-v0", object=args.object, obs=("proprio", "distances"))
    image_env = gym.make(
        "graff/Grasp-v0", object=args.object, obs=("image", "proprio", "distances")
    )
    frame_skip = state_env.unwrapped.frame_skip
    raw = raw_physics_rate(state_env.unwrapped.model, frame_skip, args.steps)
    state = env_rate(state_env, args.steps)
    image_steps = max(200, args.steps // 10)
    image = env_rate(image_env, image_steps)
    render_ms = render_pass_ms(image_env)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import gymnasium_robotics  # noqa: F401

        adroit = gym.make("AdroitHandRelocate-v1")
    adroit_raw = raw_physics_rate(adroit.unwrapped.model, adroit.unwrapped.frame_skip, args.steps)
    adroit_env = env_rate(adroit, args.steps)

    image_ms = 1000 / image
    state_ms = 1000 / state
    results = {
        "raw_physics_steps_per_s": raw,
        "env_state_steps_per_s": state,
        "env_image_steps_per_s": image,
        "rgbd_render_pass_ms": render_ms,
        "adroit_relocate_raw_steps_per_s": adroit_raw,
        "adroit_relocate_env_steps_per_s": adroit_env,
        "ratio_state_vs_raw": state / raw,
        "ratio_adroit_env_vs_its_raw": adroit_env / adroit_raw,
        "image_overhead_ms_beyond_render": image_ms - state_ms - render_ms,
        "frame_skip": frame_skip,
        "object": args.object,
    }
    if args.json:
        print(json.dumps(results, indent=2))
        return
    print(f"(a) raw mj_step x{frame_skip} on the env's model : {raw:9.0f} steps/s")
    print(f"(b) graff/Grasp-v0, state observations       : {state:9.0f} steps/s")
    print(f"(c) graff/Grasp-v0, image observations       : {image:9.0f} steps/s")
    print(f"    one egocentric RGB-D render pass         : {render_ms:9.2f} ms")
    print(f"(d) AdroitHandRelocate-v1                    : {adroit_env:9.0f} steps/s")
    print(f"    its raw physics                          : {adroit_raw:9.0f} steps/s")
    print(
        f"ratio (b)/(a)          : {state / raw:.2f}  (target >= 0.87; Adroit's own: "
        f"{adroit_env / adroit_raw:.2f})"
    )
    print(
        f"image cost beyond state: {image_ms - state_ms:.2f} ms/step = render pass "
        f"{render_ms:.2f} ms + {image_ms - state_ms - render_ms:.2f} ms (target <= 1 ms)"
    )


if __name__ == "__main__":
    main()
