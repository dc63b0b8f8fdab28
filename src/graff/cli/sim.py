"""``graff sim``: inspect the grasping environment and record episodes as videos."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from graff.cli.options import add_config_options, overrides

POLICIES = ("expert", "random", "hold")


def register(subparsers: argparse._SubParsersAction) -> None:
    sim = subparsers.add_parser("sim", help="the grasping environment (graff/Grasp-v0)")
    commands = sim.add_subparsers(dest="sim_command", metavar="SUBCOMMAND", required=True)

    info = commands.add_parser("info", help="print the observation/action spaces of an env")
    _add_env_args(info)
    info.set_defaults(func=_info)

    video = commands.add_parser(
        "video",
        help="record one episode as an MP4 (or GIF) from the third-person camera",
        description="Run one 200-step episode and save it as a video a person can watch.",
    )
    _add_env_args(video)
    video.add_argument(
        "--policy",
        default="expert",
        metavar="expert|random|hold|POLICY",
        help="scripted expert, random actions, holding still, or a trained policy (run "
        "folder, checkpoint .zip or exported folder; the env takes its training options, "
        "the flags given here on top)",
    )
    video.add_argument("--seed", type=int, default=0)
    video.add_argument("--yaw", type=float, default=None, help="object yaw in degrees")
    video.add_argument(
        "--out", type=Path, default=Path("runs/episode.mp4"), help="output file (.mp4 or .gif)"
    )
    video.set_defaults(func=_video)


TASK_FIELDS = ("action_mode", "physics", "yaw_range_deg", "distance_threshold", "held_rule")
"""``EnvConfig`` fields of the task every command that builds envs offers as options."""


def add_task_options(parser: argparse.ArgumentParser) -> None:
    """``--action-mode``, ``--physics``, ``--yaw-range``, ``--distance-threshold`` and
    ``--held-rule``: the task options of the env
    (unset: the env's defaults, or for a trained policy the options it was trained with)."""
    from graff.sim.config import ACTION_MODES, PHYSICS, EnvConfig
    from graff.sim.task import HELD_RULES

    add_config_options(
        parser, EnvConfig, TASK_FIELDS, flags={"yaw_range_deg": ("--yaw-range",)},
        choices={"action_mode": ACTION_MODES, "physics": PHYSICS, "held_rule": HELD_RULES},
        metavars={"yaw_range_deg": ("LOW", "HIGH")},
    )  # fmt: skip


def task_options(args: argparse.Namespace) -> dict:
    """The env options given by :func:`add_task_options`' flags (only those set)."""
    from graff.sim.config import EnvConfig

    return overrides(args, EnvConfig, TASK_FIELDS)


def add_noise_option(parser: argparse.ArgumentParser, verb: str) -> None:
    """``--noise [CONDITION]``: a named noise condition (a bare ``--noise`` is the paper's)."""
    from graff.sim.config import NOISE_CONDITIONS

    parser.add_argument(
        "--noise", nargs="?", const="paper", choices=NOISE_CONDITIONS, metavar="CONDITION",
        help=f"{verb} under noise: 'paper' (the paper's noisy sensing, actuation and "
        "tracking failures; a bare --noise) or 'tracking' (its tracking failures alone)",
    )  # fmt: skip


def noise_options(args: argparse.Namespace) -> dict[str, Any]:
    """The env options :func:`add_noise_option`'s flag sets."""
    return {"noise": args.noise} if args.noise else {}


def add_affordance_options(parser: argparse.ArgumentParser) -> None:
    """``--affordance-source`` and ``--affordance-checkpoint``: where the affordance points
    come from (unset: the env's default, or a trained policy's own)."""
    from graff.sim.config import AFFORDANCE_SOURCES

    parser.add_argument(
        "--affordance-source",
        choices=AFFORDANCE_SOURCES,
        help="ground_truth (the contact map), predicted (Stage I, with "
        "--affordance-checkpoint), oracle_mask (the true mask of the first frame in Stage "
        "I's place: its visible part) or surface (anywhere on the object: for objects "
        "without a contact map)",
    )
    parser.add_argument("--affordance-checkpoint", help="Stage I checkpoint for 'predicted'")


def affordance_options(args: argparse.Namespace) -> dict[str, Any]:
    """The env options :func:`add_affordance_options`' flags set."""
    options: dict[str, Any] = {}
    if args.affordance_source:
        options["affordance_source"] = args.affordance_source
    if args.affordance_checkpoint:
        options["affordance_checkpoint"] = args.affordance_checkpoint
    return options


ENV_FIELDS = ("object", "prior", "obs", "mass", "scale")
"""``EnvConfig`` fields ``graff sim`` offers besides the task options."""


def _add_env_args(parser: argparse.ArgumentParser) -> None:
    from graff.sim.config import OBS_STREAMS, PRIORS, EnvConfig

    add_config_options(
        parser, EnvConfig, ENV_FIELDS,
        choices={"prior": PRIORS, "obs": OBS_STREAMS},
        types={"object": str}, metavars={"object": "OBJECT"},
    )  # fmt: skip
    add_task_options(parser)


def _make_env(args: argparse.Namespace, render_mode: str | None = None, base: dict | None = None):
    """The env of the flags given, on top of ``base`` options (a trained policy's)."""
    import gymnasium as gym

    import graff  # noqa: F401  (registers the env)

    return gym.make("graff/Grasp-v0", render_mode=render_mode, **env_options(args, base))


def env_options(args: argparse.Namespace, base: dict | None = None) -> dict[str, Any]:
    """The env options of the flags given, on top of ``base`` options (a trained policy's)."""
    from graff.sim.config import EnvConfig

    return {**(base or {}), **overrides(args, EnvConfig, ENV_FIELDS), **task_options(args)}


def _info(args: argparse.Namespace) -> int:
    env = _make_env(args)
    unwrapped = env.unwrapped
    print(
        json.dumps(
            {
                "object": unwrapped.asset.summary(),
                "observation_space": {
                    k: [list(v.shape), str(v.dtype)]
                    for k, v in env.observation_space.spaces.items()
                },
                "action_space": [list(env.action_space.shape), str(env.action_space.dtype)],
                "dt_s": unwrapped.dt,
                "max_episode_steps": env.spec.max_episode_steps,
                "config": unwrapped.config.to_dict(),
            },
            indent=2,
        )
    )
    env.close()
    return 0


def _video(args: argparse.Namespace) -> int:
    from graff.sim.video import record_episode

    if args.policy in POLICIES:
        env = _make_env(args, render_mode="rgb_array")
        policy = _policy(args.policy, env, args.seed)
    else:
        from graff.experiment.policies import policy_factory

        if not Path(args.policy).exists():
            raise FileNotFoundError(
                f"--policy {args.policy}: no such policy (or one of {', '.join(POLICIES)})"
            )
        from graff.policy.folder import require_stage1

        make_policy, trained = policy_factory(args.policy)
        require_stage1(args.policy, env_options(args, trained))
        env = _make_env(args, render_mode="rgb_array", base=trained)
        policy = make_policy(env)
    summary = record_episode(env, policy, args.out, seed=args.seed, yaw=args.yaw)
    env.close()
    print(json.dumps(summary, indent=2))
    return 0


def _policy(name: str, env, seed: int):
    from graff.sim.policy import FunctionPolicy

    if name == "expert":
        from graff.baselines.expert import ScriptedExpert

        return ScriptedExpert(env)
    if name == "random":
        env.action_space.seed(seed)
        return FunctionPolicy(lambda obs: env.action_space.sample())
    return FunctionPolicy(lambda obs: env.unwrapped.hold_action())
