"""``graff train``: train a Stage II grasping policy with PPO, or resume one."""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

from graff.cli.evaluate import add_workers_option
from graff.cli.options import add_config_options, overrides
from graff.cli.sim import (
    add_affordance_options,
    add_noise_option,
    add_task_options,
    affordance_options,
    noise_options,
    task_options,
)
from graff.policy.config import (
    DEFAULT_PRESET,
    LR_SCHEDULES,
    NETWORKS,
    OBJECT_SAMPLING,
    PRESETS,
    VARIANTS,
    PPOConfig,
    TrainConfig,
)
from graff.sim.config import OBS_STREAMS, PRIORS, REWARD_POINTS

CURRICULUM_FIELDS = (
    "mass_curriculum", "yaw_curriculum", "start_states", "start_share", "start_share_until",
    "object_sampling",
)  # fmt: skip
"""``TrainConfig`` fields ``graff train`` offers as options (training-only departures from
the standard start)."""
PPO_FIELDS = (
    "total_steps", "n_envs", "n_workers", "learning_rate", "lr_schedule", "ent_coef", "gamma",
    "gae_lambda", "n_epochs", "vf_coef", "clip_range", "n_steps", "n_minibatches", "max_grad_norm",
    "checkpoint_every", "normalize_obs", "normalize_reward", "network", "net_width",
    "log_std_init", "use_sde", "sde_sample_freq", "torch_threads", "update_threads",
    "parallel", "inline_envs",
)  # fmt: skip
"""``PPOConfig`` fields ``graff train`` offers as ``--ppo-<field>`` options."""
PPO_FLAGS = {
    "total_steps": ("--steps", "--ppo-total-steps"),
    "n_envs": ("--n-envs", "--ppo-n-envs"),
    "n_workers": ("--n-workers", "--ppo-n-workers"),
}
"""Short names kept for the most used ones."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train",
        help="train a grasping policy with PPO (GRAFF, CoM or No-Prior), or resume one",
        description=(
            "Train one PPO policy over the given objects. Each run directory keeps its "
            "config, checkpoints, TensorBoard logs and episodes.csv; an interrupted run "
            "continues with --resume RUN."
        ),
    )
    parser.add_argument("--prior", choices=PRIORS, default="graff")
    parser.add_argument(
        "--variant",
        choices=tuple(VARIANTS),
        default="full",
        help="GRAFF ablation: contact (success reward only), map (+ affordance "
        "inputs), full (+ affordance reward)",
    )
    parser.add_argument("--objects", nargs="+", default=["mug"], help="objects to train on")
    parser.add_argument(
        "--obs",
        nargs="+",
        choices=OBS_STREAMS,
        default=None,
        help="streams (default: the preset's; proprio distances = fast state-only)",
    )
    parser.add_argument("--preset", choices=tuple(PRESETS), default=DEFAULT_PRESET)
    parser.add_argument("--seed", type=int, default=0)
    add_noise_option(parser, "train")
    add_config_options(
        parser, TrainConfig, CURRICULUM_FIELDS,
        metavars={
            "mass_curriculum": ("START", "STEPS"),
            "yaw_curriculum": ("LOW", "HIGH", "STEPS"),
            "start_states": "BANK|expert",
            "start_share_until": "STEPS",
        },
        choices={"object_sampling": OBJECT_SAMPLING},
    )  # fmt: skip
    add_task_options(parser)
    add_affordance_options(parser)
    parser.add_argument(
        "--reward-points", choices=REWARD_POINTS,
        help="what the affordance reward measures the hand against: observed (the points "
        "the policy is given) or ground_truth (the whole true region: a "
        "privileged reward for training on predicted points) (default: observed)",
    )  # fmt: skip
    ppo = parser.add_argument_group("PPO hyperparameters (unset: the preset's)")
    add_config_options(
        ppo, PPOConfig, PPO_FIELDS, prefix="ppo_", flags=PPO_FLAGS,
        choices={"network": NETWORKS, "lr_schedule": LR_SCHEDULES}, defaults="the preset's",
    )  # fmt: skip
    parser.add_argument("--out", type=Path, help="run directory (new)")
    parser.add_argument("--resume", type=Path, metavar="RUN", help="continue an interrupted run")
    parser.add_argument(
        "--init", type=Path, metavar="POLICY",
        help="start from a trained policy (run, policies/NAME or checkpoint .zip): its "
        "weights and observation statistics, with a fresh optimiser and step count",
    )  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=_train)

    export = subparsers.add_parser(
        "export",
        help="copy a trained policy into a small self-contained folder (e.g. policies/NAME)",
        description=(
            "Write the policy as tensors and arrays (network.json, weights.pt, "
            "normalizer.npz: no pickle, safe to load from anyone) with config.json, "
            "training.json and policy.json to OUT; graff evaluate OUT then evaluates it as "
            "it would the run. --for-resume instead copies what graff train --resume needs "
            "(config, episode log, start-state bank, newest checkpoint) to OUT, to commit a "
            "long run and continue it elsewhere. --convert-legacy FOLDER rewrites a policy "
            "folder of the old pickled format (model.zip, normalizer.pkl) in place."
        ),
    )
    export.add_argument("run", type=Path, nargs="?", metavar="RUN")
    export.add_argument("--out", type=Path, help="folder to write")
    export.add_argument(
        "--convert-legacy", type=Path, metavar="FOLDER",
        help="convert FOLDER from model.zip/normalizer.pkl to the safe format, in place; "
        "this UNPICKLES them, which runs any code they carry: only for folders you trust",
    )  # fmt: skip
    export.add_argument(
        "--checkpoint", type=Path, default=None, help="a checkpoints/step_N.zip of RUN"
    )
    export.add_argument(
        "--evaluation", type=Path, default=None, help="results.json to ship beside it"
    )
    export.add_argument(
        "--stage1",
        type=Path,
        default=None,
        metavar="RESULTS",
        help="for a policy on predicted points: the graff affordance reproduce --results "
        "file that made its Stage I checkpoint (recorded, so evaluation can say how to "
        "rebuild it)",
    )
    export.add_argument(
        "--for-resume", action="store_true",
        help="copy what a resume needs (newest checkpoint, not the policy) to OUT",
    )  # fmt: skip
    export.set_defaults(func=_export)

    curve = subparsers.add_parser(
        "curve",
        help="a training run's learning curve (success, held steps per bin of env steps)",
        description=(
            "Bin each RUN's training episodes by env steps and print, per bin, the share that "
            "succeeded, the mean held steps, the share that held the object at all and the "
            "final hand-affordance distance, with the training time at each checkpoint."
        ),
    )
    curve.add_argument(
        "runs", type=Path, nargs="+", metavar="RUN",
        help="a run folder, or a curve JSON that graff curve --out wrote (to plot it beside "
        "others; never evaluated again)",
    )  # fmt: skip
    curve.add_argument("--bin", type=int, default=100_000, help="env steps per bin (100000)")
    curve.add_argument(
        "--out", type=Path, help="write the curve as JSON (with its command); one RUN only"
    )
    curve.add_argument(
        "--plot", type=Path, metavar="PNG", help="draw the runs' curves side by side"
    )
    curve.add_argument(
        "--evaluate", type=int, metavar="EPISODES",
        help="also evaluate every checkpoint with EPISODES deterministic episodes per object "
        "(cached in RUN/evaluations/) and report the env steps to 30 %% success",
    )  # fmt: skip
    curve.add_argument(
        "--evaluate-every", type=int, metavar="STEPS",
        help="with --evaluate: only the first checkpoint past each multiple of STEPS",
    )  # fmt: skip
    curve.add_argument("--eval-seed", type=int, default=0, help="evaluation seed (0)")
    add_workers_option(curve)
    curve.add_argument("--no-progress", action="store_true", help="no progress bar")
    curve.set_defaults(func=_curve)


def _curve(args: argparse.Namespace) -> int:
    from graff.io import command_line, write_json
    from graff.policy.curve import plot_training_curves, training_curve

    if args.out is not None and len(args.runs) > 1:
        raise ValueError("--out takes one RUN; --plot compares several")
    if args.evaluate_every is not None and args.evaluate is None:
        raise ValueError("--evaluate-every needs --evaluate EPISODES")
    results = {
        (run.stem if run.is_file() else str(run)): (
            _saved_curve(run) if run.is_file() else training_curve(run, args.bin)
        )
        for run in args.runs
    }
    if args.evaluate is not None:
        _add_evaluations(results, args)
    for label, result in results.items():
        if len(results) > 1:
            print(label)
        _print_curve(result)
    if args.out is not None:
        write_json(args.out, {"command": command_line(), **results[str(args.runs[0])]})
    if args.plot is not None:
        print(f"wrote {plot_training_curves(results, args.plot)}")
    return 0


def _saved_curve(path: Path) -> dict:
    """A curve JSON written by ``graff curve --out``."""
    from graff.io import read_json

    saved = read_json(path, "curve")
    if not isinstance(saved, dict) or "curve" not in saved:
        raise ValueError(f"{path}: not a curve written by graff curve --out (no 'curve' key)")
    return saved


def _add_evaluations(results: dict[str, dict], args: argparse.Namespace) -> None:
    """Each run's checkpoint evaluations and its env steps to the report's success level
    (runs given as saved curves keep theirs)."""
    from graff.evaluation.protocol import EvalConfig
    from graff.experiment.checkpoint_eval import (
        STEPS_TO_SUCCESS_KEY,
        SUCCESS_LEVEL,
        evaluate_checkpoints,
        steps_to_success,
    )

    config = EvalConfig(episodes=args.evaluate, seed=args.eval_seed)
    for run, result in results.items():
        if not Path(run).is_dir():
            continue
        evaluations = evaluate_checkpoints(
            run, config, progress=not args.no_progress, workers=args.workers,
            every=args.evaluate_every,
        )  # fmt: skip
        result["evaluations"] = {str(step): row for step, row in evaluations.items()}
        result[STEPS_TO_SUCCESS_KEY] = steps_to_success(evaluations, SUCCESS_LEVEL)


def _print_curve(result: dict) -> None:
    from graff.experiment.checkpoint_eval import STEPS_TO_SUCCESS_KEY

    print(
        f"{'steps':>8} {'episodes':>8} {'success':>8} {'held/ep':>8} {'holding':>8} {'dist m':>7}"
    )
    for row in result["curve"]:
        distance = row["mean_final_affordance_distance_m"]
        print(
            f"{row['steps_up_to'] / 1e6:7.2f}M {row['episodes']:8d} {row['success']:8.3f} "
            f"{row['mean_held_steps']:8.2f} {row['episodes_holding_at_all']:8.3f} "
            f"{'-' if distance is None else f'{distance:.3f}':>7}"
        )
        for name, mine in row.get("per_object", {}).items():
            print(
                f"{name[:16]:>17} {mine['episodes']:8d} {mine['success']:8.3f} "
                f"{mine['mean_held_steps']:8.2f} {mine['episodes_holding_at_all']:8.3f}"
            )
    if "evaluations" in result:
        print(f"{'checkpoint':>10} {'episodes':>8} {'success':>8} {'stability':>9} {'held/ep':>8}")
        for step, row in result["evaluations"].items():
            print(
                f"{int(step) / 1e6:9.2f}M {row['episodes']:8d} {row['success']:8.2f} "
                f"{row['stability']:9.2f} {row['mean_held_steps']:8.1f}"
            )
        key, value = STEPS_TO_SUCCESS_KEY, result[STEPS_TO_SUCCESS_KEY]
        print(f"{key}: {'not reached' if value is None else f'{value:,}'}")


def _export(args: argparse.Namespace) -> int:
    from graff.policy.export import convert_legacy_policy, export_policy

    if args.convert_legacy is not None:
        given = (args.run, args.out, args.checkpoint, args.evaluation, args.stage1)
        if any(v is not None for v in given):
            raise ValueError(
                "--convert-legacy FOLDER takes no RUN, --out, --checkpoint, --evaluation or "
                "--stage1"
            )
        print(f"converted {convert_legacy_policy(args.convert_legacy)} (pickles removed)")
        return 0
    if args.run is None or args.out is None:
        raise ValueError("give RUN --out FOLDER, or --convert-legacy FOLDER")
    if args.for_resume:
        if any(v is not None for v in (args.checkpoint, args.evaluation, args.stage1)):
            raise ValueError("--for-resume takes no --checkpoint, --evaluation or --stage1")
        from graff.policy.train import pack_for_resume

        out = pack_for_resume(args.run, args.out)
        print(f"packed {out}; continue with: graff train --resume {out}")
        return 0
    out = export_policy(args.run, args.out, args.checkpoint, args.evaluation, args.stage1)
    print(f"exported to {out}")
    return 0


def _expert_bank(config: TrainConfig, folder: Path) -> str:
    """Record a start-state bank of the scripted expert on the config's objects."""
    from graff.baselines.start_states import record_start_states
    from graff.policy.config import env_options

    bank, counts = record_start_states(config.objects, env_options(config), seed=config.seed)
    for name, row in counts.items():
        print(f"start states of {name}: {row['states']} from {row['kept']}/{row['episodes']} "
              "expert episodes")  # fmt: skip
    return str(bank.save(folder / "start_states.npz"))


def _train(args: argparse.Namespace) -> int:
    from graff.policy.train import resume, train

    progress = not args.no_progress
    if args.resume is not None:
        if args.init is not None:
            raise ValueError("--init starts a new run; --resume continues one (give one)")
        model = resume(args.resume, progress=progress, total_steps=args.ppo_total_steps)
    else:
        if args.out is None:
            raise ValueError("give --out RUN for a new run, or --resume RUN")
        given = overrides(args, PPOConfig, PPO_FIELDS, prefix="ppo_")
        config = TrainConfig.from_preset(
            args.preset,
            prior=args.prior,
            variant=args.variant,
            objects=tuple(args.objects),
            obs=None if args.obs is None else tuple(args.obs),
            seed=args.seed,
            env={
                **noise_options(args),
                **task_options(args),
                **affordance_options(args),
                **({"reward_points": args.reward_points} if args.reward_points else {}),
            },
            **overrides(args, TrainConfig, CURRICULUM_FIELDS),
            **{f"ppo_{name}": value for name, value in given.items()},
        )
        with tempfile.TemporaryDirectory() as folder:
            if config.start_states == "expert":
                config = replace(config, start_states=_expert_bank(config, Path(folder)))
            model = train(config, args.out, progress=progress, init=args.init)
    print(f"policy saved to {model}")
    return 0
