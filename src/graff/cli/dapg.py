"""``graff dapg train``: behaviour cloning on demonstrations, then DAPG fine-tuning."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from graff.policy.config import PRESETS
from graff.sim.config import OBS_STREAMS, PRIORS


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
    parser.add_argument("--bc-epochs", type=int, help="behaviour-cloning epochs (BCConfig's)")
    parser.add_argument(
        "--obs-noise", type=float, help="noise on the demo observations (DEMO_OBS_NOISE)"
    )
    parser.add_argument("--steps", type=int, default=None, help="RL env steps (preset's)")
    parser.add_argument("--learning-rate", type=float, help="RL phase learning rate (preset's)")
    parser.add_argument("--preset", choices=tuple(PRESETS), default="cpu")
    parser.add_argument("--n-envs", type=int, default=None, help="parallel envs (preset's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--lambda0", type=float, help="demo-term weight (DAPGConfig's)")
    parser.add_argument("--lambda1", type=float, help="its decay per update (DAPGConfig's)")
    parser.add_argument("--prior", choices=PRIORS, help="the env's prior (the demos')")
    parser.add_argument("--obs", nargs="+", choices=OBS_STREAMS, help="streams (the demos')")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=_train)


def _train(args: argparse.Namespace) -> int:
    from graff.baselines.dapg import BCConfig, DAPGConfig, train_dapg
    from graff.baselines.demos import load_demos
    from graff.policy.config import TrainConfig

    recorded = load_demos(args.demos).for_objects([args.object])
    options = recorded.episodes[0].env_options  # train in the env the demos were made in
    ppo = _given(total_steps=args.steps, n_envs=args.n_envs, learning_rate=args.learning_rate)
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
        bc=BCConfig(**_given(epochs=args.bc_epochs)),
        dapg=DAPGConfig(**_given(lambda0=args.lambda0, lambda1=args.lambda1)),
        **_given(obs_noise=args.obs_noise),
        progress=not args.no_progress,
    )
    print(f"policy saved to {model}")
    return 0


def _given(**options: Any) -> dict[str, Any]:
    """The options given on the command line (the rest keep the config's defaults)."""
    return {key: value for key, value in options.items() if value is not None}
