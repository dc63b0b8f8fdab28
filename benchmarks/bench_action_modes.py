"""Palm motion under the zero action and under unit-variance random actions, per action mode.

python benchmarks/bench_action_modes.py --out results/action_modes_palm.json
"""

from __future__ import annotations

import argparse
import sys

import gymnasium as gym
import numpy as np

import graff  # noqa: F401
from graff.io import write_json


def palm_motion(mode: str, delta: float = 0.03) -> dict[str, float]:
    env = gym.make("graff/Grasp-v0", object="mug", action_mode=mode, action_delta=delta)
    env.reset(seed=0, options={"yaw": 0.0})
    palm = env.unwrapped.hand_points()[-1].copy()
    for _ in range(50):
        env.step(np.zeros(30, dtype=np.float32))
    drift = float(np.linalg.norm(env.unwrapped.hand_points()[-1] - palm))
    env.reset(seed=0, options={"yaw": 0.0})
    rng, speeds = np.random.default_rng(0), []
    for _ in range(200):
        before = env.unwrapped.hand_points()[-1].copy()
        env.step(rng.normal(size=30).astype(np.float32))
        speeds.append(np.linalg.norm(env.unwrapped.hand_points()[-1] - before))
    env.close()
    return {
        "zero_action_drift_50_steps_mm": 1000 * drift,
        "random_palm_mm_per_step": 1000 * float(np.mean(speeds)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="results/action_modes_palm.json")
    args = parser.parse_args()
    result = {"command": " ".join(["python", *sys.argv]), "absolute": palm_motion("absolute")}
    for delta in (0.03, 0.02, 0.01):
        result[f"delta_{delta}"] = palm_motion("delta", delta)
    write_json(args.out, result)
    print(result)


if __name__ == "__main__":
    main()
