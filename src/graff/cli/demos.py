"""``graff demos record``: successful scripted-expert episodes in an HDF5 file."""

from __future__ import annotations

import argparse
from pathlib import Path

from graff.cli.options import add_config_options, overrides
from graff.cli.sim import add_noise_option, noise_options
from graff.sim.config import OBS_STREAMS, PRIORS

RECORD_OPTIONS = ("per_object", "seed", "obs", "prior", "max_attempts", "action_noise")
"""Parameters of :func:`graff.baselines.demos.record_demos` offered as options."""


def register(subparsers: argparse._SubParsersAction) -> None:
    from graff.baselines.demos import record_demos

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
    parser.add_argument("--out", type=Path, required=True, metavar="FILE.h5")
    add_config_options(
        parser, record_demos, RECORD_OPTIONS,
        choices={"obs": OBS_STREAMS, "prior": PRIORS}, metavars={"action_noise": "STD"},
    )  # fmt: skip
    add_noise_option(parser, "record")
    parser.set_defaults(func=_record)


def _record(args: argparse.Namespace) -> int:
    from graff.baselines.demos import record_demos

    records = record_demos(
        args.objects,
        args.out,
        env=noise_options(args) or None,
        **overrides(args, record_demos, RECORD_OPTIONS),
    )
    for name, record in records.items():
        print(
            f"{name}: {record.successes} episodes from {record.attempts} attempts "
            f"(expert success {record.success_rate:.0%})"
        )
    print(f"demonstrations saved to {args.out}")
    return 0
