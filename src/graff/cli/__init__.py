"""The ``graff`` command line: one subcommand group per stage.

Each stage package exposes ``register(subparsers)`` in its own ``cli`` module, adding its
subcommands with a ``func(args) -> int`` default; this module only wires them together.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

STAGE_CLIS = (
    "graff.cli.sim",
    "graff.cli.objects",
    "graff.cli.affordance",
    "graff.cli.train",
    "graff.cli.evaluate",
    "graff.cli.expert",
    "graff.cli.demos",
    "graff.cli.dapg",
    "graff.quickstart",
    "graff.bench",
)
"""Modules that each define ``register(subparsers)``."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graff",
        description="GRAFF: dexterous grasping with object-centric visual affordances.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_name in STAGE_CLIS:
        importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, KeyError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"graff {args.command}: error: {message}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader went away (`graff objects list | head`): stop quietly, as Unix tools do.
        # Point stdout at devnull so the interpreter's final flush cannot fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, the shell's status for a closed pipe
