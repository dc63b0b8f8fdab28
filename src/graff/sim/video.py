"""Record episodes as videos a person can watch (MP4 via imageio-ffmpeg, or GIF)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np

from graff.sim import task
from graff.sim.policy import Policy

if TYPE_CHECKING:
    from graff.sim.grasp_env import GraspEnv


def save_video(frames: Sequence[np.ndarray], path: str | Path, fps: int) -> Path:
    """Write frames (H, W, 3) uint8 to ``path`` (.mp4 or .gif), atomically."""
    path = Path(path)
    if path.suffix.lower() not in (".mp4", ".gif"):
        raise ValueError(f"{path}: video must end in .mp4 or .gif")
    if not frames:
        raise ValueError(f"{path}: no frames to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    if path.suffix.lower() == ".mp4":
        imageio.mimsave(tmp, list(frames), fps=fps, macro_block_size=1)
    else:
        imageio.mimsave(tmp, list(frames), duration=1000 / fps, loop=0)
    tmp.replace(path)
    return path


def record_episode(
    env: gym.Env,
    policy: Policy,
    path: str | Path | Sequence[str | Path],
    seed: int = 0,
    yaw: float | None = None,
    every: int = 2,
) -> dict[str, Any]:
    """Run one episode with ``policy``, save every ``every``-th frame, and summarise it.

    ``path`` may name several files (say an MP4 and a GIF): the episode runs once and each
    file gets the same frames; GIFs keep every second one (half the frame rate, a quarter
    of the size).
    """
    paths = [Path(path)] if isinstance(path, str | Path) else [Path(p) for p in path]
    if env.render_mode != "rgb_array":
        raise ValueError("record_episode needs an env made with render_mode='rgb_array'")
    obs, info = env.reset(seed=seed, options=None if yaw is None else {"yaw": yaw})
    policy.reset()
    frames = [cast(np.ndarray, env.render())]  # rgb_array mode: one frame per call
    successes, total_reward, steps = [], 0.0, 0
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy.act(obs))
        total_reward += float(reward)
        successes.append(bool(info["held"]))
        steps += 1
        done = terminated or truncated
        if steps % every == 0 or done:
            frames.append(cast(np.ndarray, env.render()))
    fps = 1 / (cast("GraspEnv", env.unwrapped).dt * every)
    for target in paths:
        gif = target.suffix.lower() == ".gif"
        save_video(
            frames[::2] if gif else frames, target, fps=max(1, round(fps / (2 if gif else 1)))
        )
    return {
        "video": str(paths[0]),
        "object": info["object"],
        "steps": steps,
        "return": total_reward,
        "success_steps": int(sum(successes)),
        "held_last_50": task.episode_success(successes) and not info["unstable"],
        "final_affordance_distance": info.get("affordance_distance"),
        "unstable": bool(info["unstable"]),
    }
