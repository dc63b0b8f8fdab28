"""``graff dapg train``: behaviour cloning on demonstrations, then DAPG fine-tuning."""

from __future__ import annotations

import argparse
from pathlib import Path

from graff.baselines.dapg_config import DEMO_OBS_NOISE, BCConfig, DAPGConfig
from graff.cli.options import add_config_options, overrides
from graff.policy.config import DEFAULT_PRESET, PRESETS, PPOConfig
from graff.sim.config import OBS_STREAMS, PRIORS

BC_FIELDS = ("epochs", "batch_size", "learning_rate")
"""``BCConfig`` fields offered as ``--bc-<field>``."""
DAPG_FIELDS = ("lambda0", "lambda1", "demo_batch_size", "scale_by_advantage")
"""``DAPGConfig`` fields offered as ``--<field>``."""
PPO_FIELDS = ("total_steps", "n_envs", "n_workers", "learning_rate", "ent_coef", "n_steps")
"""``PPOConfig`` fields of the RL phase offered as ``--ppo-<field>``."""
PPO_FLAGS = {
    "total_steps": ("--steps", "--ppo-total-steps"),
    "n_envs": ("--n-envs", "--ppo-n-envs"),
    "n_workers": ("--n-workers", "--ppo-n-workers"),
    "learning_rate": ("--learning-rate", "--ppo-learning-rate"),
}


def register(subparsers: argparse._SubParsersAction) -> None:
    dapg = subparsers.add_parser("dapg", help="DAPG: demo-augmented policy gradient baseline")
    commands = dapg.add_subparsers(dest="dapg_command", metavar="COMMAND", required=True)
    parser = commands.add_parser(
        "train",
        help="behaviour cloning, then PPO with DAPG's demo term",
        description=(
            "Pretrain GRAFF's policy network by behaviour cloning on the demonstrations of "
            "one object, then fine-tune it with PPO plus DAPG's decaying demo term. "
            "--steps 0 is behaviour cloning alone. The run directory is like graff train's: "
            "graff evaluate RUN works on it."
        ),
    )
    parser.add_argument("--demos", type=Path, required=True, metavar="FILE.h5")
    parser.add_argument("--object", required=True, help="the object to train on")
    parser.add_argument("--out", type=Path, required=True, metavar="RUN", help="new run folder")
    parser.add_argument("--preset", choices=tuple(PRESETS), default=DEFAULT_PRESET)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--prior", choices=PRIORS, help="the env's prior (default: the demos')")
    parser.add_argument(
        "--obs", nargs="+", choices=OBS_STREAMS, help="streams (default: the demos')"
    )
    parser.add_argument(
        "--obs-noise",
        type=float,
        help="std of the noise on the normalised demo observations (default: DEMO_OBS_NOISE)",
    )
    add_config_options(
        parser.add_argument_group("behaviour cloning"), BCConfig, BC_FIELDS, prefix="bc_"
    )
    add_config_options(parser.add_argument_group("DAPG's demo term"), DAPGConfig, DAPG_FIELDS)
    add_config_options(
        parser.add_argument_group("PPO of the RL phase (unset: the preset's)"),
        PPOConfig, PPO_FIELDS, prefix="ppo_", flags=PPO_FLAGS, defaults="the preset's",
    )  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=_train)


def _train(args: argparse.Namespace) -> int:
    from graff.baselines.dapg import train_dapg
    from graff.baselines.demos import load_demos
    from graff.policy.config import TrainConfig

    recorded = load_demos(args.demos).for_objects([args.object])
    options = recorded.episodes[0].env_options  # train in the env the demos were made in
    ppo = overrides(args, PPOConfig, PPO_FIELDS, prefix="ppo_")
    config = TrainConfig.from_preset(
        args.preset,
        prior=args.prior or options["prior"],
        objects=(args.object,),
        obs=tuple(args.obs or options["obs"]),
        seed=args.seed,
        env={k: v for k, v in options.items() if k not in ("object", "obs", "prior")},
        **{f"ppo_{name}": value for name, value in ppo.items()},
    )
    model = train_dapg(
        recorded,
        config,
        args.out,
        bc=BCConfig(**overrides(args, BCConfig, BC_FIELDS, prefix="bc_")),
        dapg=DAPGConfig(**overrides(args, DAPGConfig, DAPG_FIELDS)),
        obs_noise=DEMO_OBS_NOISE if args.obs_noise is None else args.obs_noise,
        progress=not args.no_progress,
    )
    print(f"policy saved to {model}")
    return 0
