"""``graff expert``: run the scripted expert, the simulation's physics check.

``graff expert run --objects mug hammer --episodes 20`` runs the expert on each object with
yaws spread evenly over [0°, 180°] and reports success (held off the table for the last 50
steps), stability (the held grasp survives a push along each of six axes) and functionality
(a successful grasp within a distance threshold of the affordance region).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from graff.evaluation import metrics

_DESCRIPTION = (
    "Run the scripted expert (privileged state: object pose and ground-truth affordance "
    "points) on each object for K episodes with yaws spread evenly over [0, 180] degrees, "
    "and report per-object success (object held off the table for the last 50 of 200 "
    "steps), stability (the grasp holds through a push of --force N along each of six axes, "
    "each from the end-of-episode state) and functionality (a successful grasp with the "
    "hand within --functional-threshold of the affordance region)."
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
    run.add_argument("--episodes", type=int, default=10, help="episodes per object (default: 10)")
    run.add_argument("--seed", type=int, default=0, help="seed of the first episode (default: 0)")
    run.add_argument(
        "--mass", type=float, default=None, help="object mass in kg (default: the object's)"
    )
    run.add_argument(
        "--force",
        type=float,
        default=metrics.PERTURBATION_FORCE_N,
        help=f"stability push in N (default: {metrics.PERTURBATION_FORCE_N})",
    )
    run.add_argument(
        "--functional-threshold",
        type=float,
        default=metrics.FUNCTIONAL_DISTANCE_M,
        metavar="M",
        help=f"functionality distance threshold in m (default: {metrics.FUNCTIONAL_DISTANCE_M})",
    )
    run.add_argument("--no-stability", action="store_true", help="skip the stability test (faster)")
    run.add_argument(
        "--video",
        type=Path,
        default=None,
        metavar="DIR",
        help="save each object's first episode as DIR/OBJECT.mp4 (half speed)",
    )
    run.add_argument("--json", action="store_true", help="print the results as JSON")
    run.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    results = evaluate_expert(
        args.objects,
        episodes=args.episodes,
        seed=args.seed,
        mass=args.mass,
        force=args.force,
        functional_threshold=args.functional_threshold,
        stability=not args.no_stability,
        video_dir=args.video,
    )
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(_table(results))
    return 0


def evaluate_expert(
    objects: list[str],
    episodes: int,
    seed: int = 0,
    mass: float | None = None,
    force: float = metrics.PERTURBATION_FORCE_N,
    functional_threshold: float = metrics.FUNCTIONAL_DISTANCE_M,
    stability: bool = True,
    video_dir: Path | None = None,
) -> dict[str, Any]:
    """Run the expert on each object; per-object and mean success, stability, functionality.

    Returns ``{"per_object": {name: {"success", "stability", "functionality", "episodes"}},
    "mean": {...}}``; rates are shares of all episodes (functionality counts functional
    successful grasps).
    """
    import gymnasium as gym

    import graff  # noqa: F401  (registers the env)
    from graff.baselines.expert import ScriptedExpert, run_episode
    from graff.evaluation.protocol import evenly_spread_yaws, stability_test
    from graff.sim.video import save_video

    per_object: dict[str, dict[str, float]] = {}
    yaws = evenly_spread_yaws(episodes)
    for name in objects:
        record = video_dir is not None
        env = gym.make(
            "graff/Grasp-v0", object=name, mass=mass, render_mode="rgb_array" if record else None
        )
        expert = ScriptedExpert(env)
        counts = {"success": 0, "stability": 0, "functionality": 0}
        for k, yaw in enumerate(yaws):
            result = run_episode(env, expert, seed=seed + k, yaw=float(yaw), record=record)
            success = result.held(metrics.HOLD_STEPS)
            stable = (
                success and stability and stability_test(env, force, metrics.PERTURBATION_STEPS)
            )
            functional = metrics.grasp_functional(
                success, result.affordance_distance[-1], functional_threshold
            )
            counts["success"] += success
            counts["stability"] += bool(stable)
            counts["functionality"] += functional
            if record:
                assert video_dir is not None
                save_video(result.frames, video_dir / f"{result.object}.mp4", fps=50)
                record = False
        env.close()
        row = {key: value / episodes for key, value in counts.items()}
        per_object[name] = {**row, "episodes": episodes}
    keys = ("success", "stability", "functionality")
    mean = {key: sum(row[key] for row in per_object.values()) / len(per_object) for key in keys}
    return {"per_object": per_object, "mean": mean}


def _table(results: dict[str, Any]) -> str:
    lines = [f"{'object':<16}{'success':>9}{'stability':>11}{'function':>10}"]
    rows = [*results["per_object"].items(), ("mean", results["mean"])]
    for name, row in rows:
        lines.append(
            f"{name:<16}{row['success']:>9.2f}{row['stability']:>11.2f}{row['functionality']:>10.2f}"
        )
    return "\n".join(lines)
