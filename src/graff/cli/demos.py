"""``graff demos record``: successful scripted-expert episodes in an HDF5 file."""

from __future__ import annotations

import argparse
from pathlib import Path

from graff.sim.config import OBS_STREAMS, PRIORS


def register(subparsers: argparse._SubParsersAction) -> None:
    demos = subparsers.add_parser("demos", help="demonstrations from the scripted expert")
    commands = demos.add_subparsers(dest="demos_command", metavar="COMMAND", required=True)
    parser = commands.add_parser(
        "record",
        help="record successful expert episodes (HDF5)",
        description=(
            "Run the scripted expert at random yaws and keep the episodes that hold the "
            "object off the table for the last 50 steps, until --per-object of them per "
            "object (at most --max-attempts tries each)."
        ),
    )
    parser.add_argument("--objects", nargs="+", required=True, help="objects to demonstrate")
    parser.add_argument("--per-object", type=int, default=25, help="successful episodes each")
    parser.add_argument("--out", type=Path, required=True, metavar="FILE.h5")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--obs",
        nargs="+",
        choices=OBS_STREAMS,
        default=["proprio", "distances"],
        help="observation streams to record",
    )
    parser.add_argument("--prior", choices=PRIORS, default="graff", help="the env's prior")
    parser.add_argument("--max-attempts", type=int, help="tries per object (4 x --per-object)")
    parser.add_argument("--noise", action="store_true", help="record with the paper's noise")
    parser.add_argument(
        "--action-noise",
        type=float,
        default=0.0,
        metavar="STD",
        help="noisy recording (DART): executed actions get Gaussian noise of this std, the "
        "stored labels stay the expert's (default 0)",
    )
    parser.set_defaults(func=_record)


def _record(args: argparse.Namespace) -> int:
    from graff.baselines.demos import record_demos

    records = record_demos(
        args.objects,
        args.out,
        per_object=args.per_object,
        seed=args.seed,
        obs=tuple(args.obs),
        prior=args.prior,
        env={"noise": "paper"} if args.noise else None,
        max_attempts=args.max_attempts,
        action_noise=args.action_noise,
    )
    for name, record in records.items():
        print(
            f"{name}: {record.successes} episodes from {record.attempts} attempts "
            f"(expert success {record.success_rate:.0%})"
        )
    print(f"demonstrations saved to {args.out}")
    return 0
