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
from graff.sim.rollout import EpisodeLog, rollout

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

    The camera follows the object up (:func:`graff.sim.entities.follow_camera`) and each
    frame carries a banner: the step, whether the object is held, and on the last frame the
    episode's outcome. ``path`` may name several files (say an MP4 and a GIF): the episode
    runs once and each file gets the same frames; GIFs keep every second one (half the frame
    rate, a quarter of the size).
    """
    paths = [Path(path)] if isinstance(path, str | Path) else [Path(p) for p in path]
    if env.render_mode != "rgb_array":
        raise ValueError("record_episode needs an env made with render_mode='rgb_array'")
    frames: list[np.ndarray] = []
    raw: list[np.ndarray] = []

    def on_step(log: EpisodeLog) -> None:
        if log.length % every == 0:
            raw.append(cast(np.ndarray, env.render()))  # rgb_array mode: one frame per call
            frames.append(annotate(raw[-1], step_banner(log)))

    log = rollout(env, policy, seed=seed, yaw=yaw, on_step=on_step).log
    if log.length % every != 0:
        raw.append(cast(np.ndarray, env.render()))
    frames[len(raw) - 1 :] = [annotate(raw[-1], outcome_banner(log))]
    fps = 1 / (cast("GraspEnv", env.unwrapped).dt * every)
    for target in paths:
        gif = target.suffix.lower() == ".gif"
        save_video(
            frames[::2] if gif else frames, target, fps=max(1, round(fps / (2 if gif else 1)))
        )
    return {
        "video": str(paths[0]),
        "object": log.info["object"],
        "steps": log.length,
        "return": log.return_,
        "success_steps": int(sum(log.held)),
        "held_last_50": log.success(),
        "final_affordance_distance": log.info.get("affordance_distance"),
        "unstable": log.unstable,
    }


Banner = tuple[str, tuple[int, int, int]]
"""A line of text and its background colour."""
HELD_COLOUR, FREE_COLOUR, FAILED_COLOUR = (30, 140, 60), (90, 90, 90), (170, 40, 40)


def step_banner(log: EpisodeLog) -> Banner:
    """The step and whether the object is held at it."""
    held = bool(log.held and log.held[-1])
    streak = task.held_streak(log.held)
    text = f"step {log.length:3d}  " + (f"held ({streak} steps)" if held else "not held")
    return text, HELD_COLOUR if held else FREE_COLOUR


def outcome_banner(log: EpisodeLog) -> Banner:
    """The episode's outcome under the task's success rule."""
    if log.success():
        return f"step {log.length}  SUCCESS: held the last {task.HOLD_STEPS} steps", HELD_COLOUR
    reason = "simulation unstable" if log.unstable else f"held {sum(log.held)} steps in all"
    return f"step {log.length}  FAILED: {reason}", FAILED_COLOUR


def annotate(frame: np.ndarray, banner: Banner) -> np.ndarray:
    """``frame`` with ``banner`` drawn across its top."""
    from PIL import Image, ImageDraw, ImageFont

    text, colour = banner
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    height = max(16, frame.shape[0] // 16)
    draw.rectangle((0, 0, frame.shape[1], height), fill=colour)
    font = ImageFont.load_default(size=int(height * 0.7))
    draw.text((8, height // 2), text, fill=(255, 255, 255), font=font, anchor="lm")
    return np.asarray(image)
