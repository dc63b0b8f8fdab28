"""``graff evaluate``: success, stability and functionality of any policy."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from graff.cli.options import add_config_options, overrides
from graff.cli.sim import (
    add_affordance_options,
    add_noise_option,
    add_task_options,
    affordance_options,
    noise_options,
    task_options,
)
from graff.evaluation import metrics
from graff.evaluation.journal import EpisodeJournal, journal_path

if TYPE_CHECKING:
    from graff.evaluation.protocol import EvalConfig


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "evaluate",
        help="evaluate policies: success, stability, functionality per object",
        description=(
            "Evaluate one or more policies (run directories of graff train, 'expert' or "
            "'random') over yaws spread evenly in each object's own yaw range with "
            "deterministic actions. Several runs (seeds) give mean +- std."
        ),
    )
    parser.add_argument("policies", nargs="+", metavar="RUN_OR_POLICY")
    parser.add_argument("--objects", nargs="+", help="objects (default: the run's training set)")
    add_noise_option(parser, "evaluate")
    parser.add_argument("--mass-ratios", type=float, nargs="+", help="m/m0 grid (with scales)")
    parser.add_argument("--scale-ratios", type=float, nargs="+", help="s/s0 grid (with masses)")
    add_affordance_options(parser)
    add_protocol_options(parser)
    add_workers_option(parser)
    add_task_options(parser)
    parser.add_argument("--out", type=Path, help="write results.json and episodes.csv here")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--no-progress", action="store_true")
    parser.set_defaults(func=_evaluate)
    register_yaws(subparsers)
    register_experiment(subparsers)


def register_yaws(subparsers: argparse._SubParsersAction) -> None:
    yaws = subparsers.add_parser(
        "yaws",
        help="success against start yaw, from evaluation, expert or training episodes",
        description=(
            "Bin the episodes of each TABLE (an episodes.csv, or a folder holding one: "
            "graff evaluate --out, graff expert run --out, a training run) by their start yaw "
            "and print the success rate and mean held streak per bin."
        ),
    )
    yaws.add_argument("tables", type=Path, nargs="+", metavar="TABLE")
    yaws.add_argument("--object", help="the object, where a table holds several")
    yaws.add_argument("--bins", type=int, default=10, help="yaw bins (10)")
    yaws.add_argument(
        "--range", type=float, nargs=2, metavar=("LOW", "HIGH"),
        help="yaw range in degrees (default: the yaws' span, rounded out to 10)",
    )  # fmt: skip
    yaws.add_argument(
        "--after", type=int, metavar="STEPS", help="training tables: episodes after STEPS only"
    )
    yaws.add_argument("--labels", nargs="+", help="one label per TABLE (default: folder names)")
    yaws.add_argument("--plot", type=Path, metavar="PNG", help="draw success against yaw")
    yaws.add_argument("--out", type=Path, help="write the tables as JSON (with the command)")
    yaws.set_defaults(func=_yaws)


def _yaws(args: argparse.Namespace) -> int:
    from graff.evaluation.yaws import plot_success_by_yaw, read_episodes, success_by_yaw
    from graff.io import command_line, write_json

    labels = args.labels or [_table_label(path) for path in args.tables]
    if len(labels) != len(args.tables):
        raise ValueError(f"{len(labels)} labels for {len(args.tables)} tables")
    yaw_range = tuple(args.range) if args.range else None
    tables = {
        label: success_by_yaw(
            read_episodes(path, after=args.after), args.bins, yaw_range, args.object
        )
        for label, path in zip(labels, args.tables, strict=True)
    }
    for label, table in tables.items():
        print(f"{label}: {table['object']}, {table['episodes']} episodes")
        print(f"{'yaw':>15} {'episodes':>8} {'success':>8} {'held':>7}")
        for b in table["bins"]:
            success = "-" if b["success"] is None else f"{b['success']:.2f}"
            held = "-" if b["mean_held_steps"] is None else f"{b['mean_held_steps']:.1f}"
            print(
                f"{b['yaw_low']:6.1f}-{b['yaw_high']:6.1f}° {b['episodes']:8d} "
                f"{success:>8} {held:>7}"
            )
    if args.out is not None:
        write_json(args.out, {"command": command_line(), "tables": tables})
    if args.plot is not None:
        print(f"wrote {plot_success_by_yaw(tables, args.plot)}")
    return 0


def _table_label(path: Path) -> str:
    return path.name if path.is_dir() else path.parent.name or path.stem


EVAL_FIELDS = (
    "episodes", "seed", "functional_threshold", "force", "perturb_steps", "stability",
    "stability_protocol",
)  # fmt: skip
"""``EvalConfig`` fields every evaluating command offers as options."""


def add_protocol_options(
    parser: argparse.ArgumentParser, defaults: EvalConfig | None = None
) -> None:
    """The evaluation protocol's options, one per :data:`EVAL_FIELDS` field of ``EvalConfig``
    (``defaults``: the command's own protocol, when it differs from ``EvalConfig()``)."""
    from graff.evaluation.protocol import EvalConfig

    add_config_options(
        parser, EvalConfig, EVAL_FIELDS, defaults=defaults,
        choices={"stability_protocol": metrics.STABILITY_PROTOCOLS},
        metavars={"functional_threshold": "M"},
    )  # fmt: skip


def add_workers_option(parser: argparse.ArgumentParser) -> None:
    """``--workers N``: episodes in N processes (the results do not depend on N)."""
    parser.add_argument(
        "--workers", type=int, default=1, metavar="N",
        help="run the episodes in N processes; the results are the same for any N (1)",
    )  # fmt: skip


def eval_config(args: argparse.Namespace, defaults: EvalConfig | None = None) -> EvalConfig:
    """``defaults`` (``EvalConfig()`` if None) with :func:`add_protocol_options`' options
    given on the command line."""
    from graff.evaluation.protocol import EvalConfig

    return replace(defaults or EvalConfig(), **overrides(args, EvalConfig, EVAL_FIELDS))


def register_experiment(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "experiment",
        help="run a grid of methods x seeds x conditions x objects, then a report",
        description=(
            "Train every method x seed of GRID.yaml, evaluate each on every object and "
            "condition, collect results.csv/json and write report/report.md. Finished "
            "cells are skipped, so an interrupted grid resumes."
        ),
    )
    parser.add_argument("grid", type=Path, metavar="GRID.yaml")
    parser.add_argument("--out", type=Path, help="output folder (default runs/<grid name>)")
    parser.add_argument("--address", help="Ray cluster address ('local' starts one here)")
    parser.add_argument("--no-report", action="store_true", help="skip the report")
    parser.set_defaults(func=_experiment)

    report = subparsers.add_parser(
        "report", help="(re)write the figures and report.md of a finished grid"
    )
    report.add_argument("out", type=Path, metavar="GRID_OUT")
    report.add_argument("--no-videos", action="store_true", help="skip recording videos")
    report.set_defaults(func=_report)

    results = subparsers.add_parser(
        "results",
        help="write docs/results.md from results/*.json (each figure with its command)",
    )
    results.add_argument("--results", type=Path, default=Path("results"), help="folder of JSON")
    results.add_argument("--out", type=Path, default=Path("docs/results.md"))
    results.set_defaults(func=_results)


def _experiment(args: argparse.Namespace) -> int:
    from graff.experiment.grid import GridSpec, run_grid
    from graff.experiment.report import write_report

    spec = GridSpec.from_file(args.grid)
    out = args.out or Path("runs") / spec.name
    table = run_grid(spec, out, address=args.address)
    print(f"results: {table}")
    if not args.no_report:
        print(f"report: {write_report(out)}")
    return 0


def _results(args: argparse.Namespace) -> int:
    from graff.experiment.results_doc import write_results_doc

    print(f"wrote {write_results_doc(args.results, args.out)}")
    return 0


def _report(args: argparse.Namespace) -> int:
    from graff.experiment.report import write_report

    print(f"report: {write_report(args.out, videos=not args.no_videos)}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from graff.evaluation.protocol import (
        evaluate,
        mass_scale_grid,
        mean_and_std_over_runs,
        write_results,
    )
    from graff.experiment.policies import policy_factory
    from graff.policy.folder import require_stage1

    config = eval_config(args)
    if bool(args.mass_ratios) != bool(args.scale_ratios):
        raise ValueError("give both --mass-ratios and --scale-ratios for the robustness grid")
    results: list[dict[str, Any]] = []
    journals: list[EpisodeJournal | None] = []
    for spec in args.policies:
        if spec not in ("expert", "random") and not Path(spec).exists():
            raise FileNotFoundError(f"{spec}: no such run directory (or use expert / random)")
        make_policy, trained_options = policy_factory(spec)
        options = _eval_options(trained_options, args)
        require_stage1(spec, options)
        objects = args.objects or list(trained_options.get("object", ["mug"]))
        progress = not args.no_progress
        if args.mass_ratios:
            grid = mass_scale_grid(
                make_policy, objects, args.mass_ratios, args.scale_ratios, options, config, progress
            )
            result = {"policy": spec, "grid": grid, "config": config.__dict__}
        else:
            journal = open_journal(
                args.out, len(results), {"policy": spec}, objects, config, options
            )
            evaluation = evaluate(
                make_policy, objects, options, config, progress, journal, args.workers
            )
            result = {"policy": spec, **evaluation.to_json()}
            journals.append(journal)
        results.append(result)
    summary: dict[str, Any] = (
        results[0]
        if len(results) == 1
        else {
            "runs": [{k: v for k, v in r.items() if k != "episodes"} for r in results],
            "mean_std": mean_and_std_over_runs(results) if "mean" in results[0] else None,
        }
    )
    if args.out:
        write_results(summary if len(results) > 1 else results[0], args.out)
    for journal in journals:
        if journal is not None:
            journal.remove()
    printable = {k: v for k, v in summary.items() if k != "episodes"}
    if args.json:
        print(json.dumps(printable, indent=2, default=str))
    else:
        print_table(results)
    return 0


def open_journal(
    out: Path | None,
    index: int,
    label: dict[str, Any],
    objects: list[str],
    config: EvalConfig,
    options: dict[str, Any],
) -> EpisodeJournal | None:
    """The episode journal of the ``index``-th policy evaluated into ``out`` (None without
    ``--out``): an interrupted run with the same settings resumes from it."""
    if out is None:
        return None
    settings = {**label, "objects": [str(o) for o in objects], "config": asdict(config),
                "env_options": options}  # fmt: skip
    return EpisodeJournal(journal_path(out, index), settings)


def _eval_options(trained: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    options = {k: v for k, v in trained.items() if k != "object"}
    options.update(noise_options(args))
    options.update(affordance_options(args))
    options.update(task_options(args))
    return options


def _cell(value: float | None, width: int, digits: int = 2) -> str:
    """A table cell; a metric that was not measured (None) shows as '-'."""
    if value is None:
        return f"{'-':>{width}}"
    return f"{value:{width}.{digits}f}"


def print_table(results: list[dict[str, Any]]) -> None:
    """Print each result's per-object metrics and their mean as a text table."""
    for result in results:
        print(f"policy: {result['policy']}")
        if "grid" in result:
            print(f"{'m/m0':>6} {'s/s0':>6} {'success':>8} {'stability':>9} {'function':>8}")
            for row in result["grid"]:
                print(
                    f"{row['mass_ratio']:6.2f} {row['scale_ratio']:6.2f} {row['success']:8.2f} "
                    f"{row['stability']:9.2f} {_cell(row['functionality'], 8)}"
                )
            continue
        print(
            f"{'object':<20} {'success':>8} {'stability':>9} {'function':>8} {'aff dist':>8} "
            f"{'pts err':>8} {'pts miss':>8} {'held/ep':>8} {'holding':>8}  failures"
        )
        rows = {**result["per_object"], "MEAN": result["mean"]}
        failures = result.get("failures", {})
        for name, row in rows.items():
            reasons = ", ".join(f"{k} {v}" for k, v in failures.get(name, {}).items())
            print(
                f"{name:<20} {row['success']:8.2f} {row['stability']:9.2f} "
                f"{_cell(row['functionality'], 8)} {row['final_affordance_distance']:8.3f} "
                f"{_cell(row.get('affordance_point_error'), 8, 3)} "
                f"{_cell(row.get('affordance_region_miss'), 8, 3)} "
                f"{row['mean_held_steps']:8.1f} {row['holding_at_all']:8.2f}  {reasons}".rstrip()
            )
