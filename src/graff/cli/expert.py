"""``graff expert``: run the scripted expert, the simulation's physics check.

``graff expert run --objects mug hammer --episodes 20`` evaluates
:class:`~graff.baselines.expert.ScriptedExpert` with graff's evaluation protocol
(:func:`graff.evaluation.protocol.evaluate`): yaws spread evenly over each object's yaw
range, success, stability and functionality per object. It is ``graff evaluate expert``
with the expert's extras (a mass override, no-stability, videos); ``--json`` prints the same shape.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from graff.baselines.expert import ExpertConfig, ScriptedExpert
from graff.cli.evaluate import add_protocol_options, add_workers_option
from graff.cli.options import add_config_options, overrides
from graff.cli.sim import add_affordance_options, add_task_options, affordance_options, task_options

if TYPE_CHECKING:
    from graff.evaluation.protocol import EvalConfig
    from graff.sim.grasp_env import GraspEnv

EXPERT_FIELDS = ("rehearsals", "rolls")
"""``ExpertConfig`` fields ``graff expert run`` offers as options."""


def _expert_protocol() -> EvalConfig:
    from graff.evaluation.protocol import EvalConfig

    return EvalConfig(episodes=10)


_DESCRIPTION = (
    "Run the scripted expert (privileged state: object pose and ground-truth affordance "
    "points) on each object for K episodes with yaws spread evenly over each object's yaw range, "
    "and report per-object success (object held off the table for the last 50 of 200 "
    "steps), stability (the grasp holds through a push of --force N along each of six axes, "
    "each from the end-of-episode state) and functionality (the share of successful grasps "
    "with the hand within --functional-threshold of the affordance region)."
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``expert`` command group to the ``graff`` parser."""
    parser = subparsers.add_parser(
        "expert",
        help="the scripted expert: grasp every object with privileged state",
        description="The scripted expert: graff's physics check that objects can be grasped.",
    )
    actions = parser.add_subparsers(dest="expert_command", metavar="ACTION", required=True)
    run = actions.add_parser(
        "run",
        help="run the expert and report success, stability and functionality per object",
        description=_DESCRIPTION,
    )
    run.add_argument(
        "--objects",
        nargs="+",
        required=True,
        metavar="OBJECT",
        help="objects: built-in names (mug, mug-3), contactdb:NAME, asset folders or meshes",
    )
    run.add_argument(
        "--mass", type=float, default=None, help="object mass in kg (default: the object's)"
    )
    add_affordance_options(run)
    add_protocol_options(run, defaults=_expert_protocol())
    add_workers_option(run)
    add_task_options(run)
    add_config_options(run, ExpertConfig, EXPERT_FIELDS, metavars={"rehearsals": "N"})
    run.add_argument(
        "--video",
        type=Path,
        default=None,
        metavar="DIR",
        help="record each object's first --video-episodes episodes as DIR/NAME-K.mp4",
    )
    run.add_argument(
        "--video-episodes",
        type=int,
        default=1,
        metavar="N",
        help="episodes per object to record with --video (default: 1)",
    )
    run.add_argument("--out", type=Path, help="write results.json and episodes.csv here")
    run.add_argument("--json", action="store_true", help="print the results as JSON")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)

    bank = actions.add_parser(
        "bank",
        help="record a start-state bank from the expert's successful episodes",
        description=(
            "Run the expert at yaws spread over each object's range and bank, from each "
            "episode that succeeds, the full physics state at every second step from the "
            "approach to 30 steps after the first hold: start states for "
            "graff train --start-states BANK."
        ),
    )
    bank.add_argument("--objects", nargs="+", required=True, metavar="OBJECT")
    bank.add_argument(
        "--episodes", type=int, default=None, help="expert episodes per object (default: 40)"
    )
    bank.add_argument("--seed", type=int, default=0)
    bank.add_argument("--out", type=Path, required=True, help="the bank to write (.npz)")
    bank.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_task_options(bank)
    bank.set_defaults(func=_bank)


def _bank(args: argparse.Namespace) -> int:
    from graff.baselines.start_states import BANK_EPISODES, record_start_states

    episodes = BANK_EPISODES if args.episodes is None else args.episodes
    bank, counts = record_start_states(
        args.objects, task_options(args), episodes=episodes, seed=args.seed,
        progress=not args.no_progress,
    )  # fmt: skip
    path = bank.save(args.out)
    for name, row in counts.items():
        print(f"{name}: {row['states']} states from {row['kept']}/{row['episodes']} episodes")
    print(f"bank {bank.digest} written to {path}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from graff.cli.evaluate import eval_config, open_journal, print_table
    from graff.evaluation.protocol import evaluate, write_results

    if args.video_episodes < 1:
        raise ValueError(f"--video-episodes must be >= 1, got {args.video_episodes}")
    expert = ExpertConfig(**overrides(args, ExpertConfig, EXPERT_FIELDS))
    config = eval_config(args, defaults=_expert_protocol())
    options: dict[str, Any] = {} if args.mass is None else {"mass": args.mass}
    options.update(affordance_options(args))
    options.update(task_options(args))
    label = {
        "policy": "expert",
        "expert": {"rehearsals": expert.rehearsals, "rolls": list(expert.rolls)},
    }
    journal = open_journal(args.out, 0, label, args.objects, config, options)
    result = {
        **label,
        **evaluate(
            lambda env: ScriptedExpert(env, expert), args.objects, options, config,
            progress=not args.no_progress, journal=journal, workers=args.workers,
        ).to_json(),
    }  # fmt: skip
    if args.out:
        write_results(result, args.out)
    if journal is not None:
        journal.remove()
    if args.video is not None:
        record_videos(args.objects, args.video, config, args.video_episodes, options, expert)
    if args.json:
        printable = {k: v for k, v in result.items() if k != "episodes"}
        print(json.dumps(printable, indent=2, default=str))
    else:
        print_table([result])
    return 0


def record_videos(
    objects: list[str],
    folder: Path,
    config: EvalConfig,
    count: int,
    env_options: dict[str, Any] | None = None,
    expert: ExpertConfig | None = None,
) -> list[Path]:
    """Record the expert's first ``count`` protocol episodes per object (same seeds and yaws).

    Videos go to ``folder/NAME-K.mp4``, NAME the object's name (``:`` becomes ``_``).
    """
    import gymnasium as gym

    from graff.evaluation.protocol import protocol_yaws
    from graff.sim.video import record_episode

    options = env_options or {}
    paths = []
    for name in objects:
        env = gym.make("graff/Grasp-v0", object=name, render_mode="rgb_array", **options)
        policy = ScriptedExpert(env, expert)
        asset = cast("GraspEnv", env.unwrapped).asset
        stem = asset.name.replace(":", "_")
        yaws = protocol_yaws(asset, config.episodes, options.get("yaw_range_deg"))[:count]
        for k, yaw in enumerate(yaws):
            path = folder / f"{stem}-{k}.mp4"
            record_episode(env, policy, path, seed=config.seed + k, yaw=float(yaw))
            paths.append(path)
        env.close()
    return paths
