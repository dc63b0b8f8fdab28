"""Learning curves of a training run from its ``episodes.csv`` and ``training.json``.

:func:`training_curve` bins the run's training episodes by env steps and reports, per bin,
how often an episode succeeded (held for its last 50 steps), how many steps it held the
object on average, how many episodes held it at all, and the final hand-affordance distance
(per object too, for a run over several objects); with the wall-clock training time at
each checkpoint, so that a checkpoint can be chosen by time budget.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from graff.io import read_json, save_png


def episode_rows(path: str | Path, upto: int | None = None) -> list[dict[str, str]]:
    """The rows of an ``episodes.csv``, without the episodes a resumed run did again
    (:func:`drop_redone_episodes`). ``upto`` also drops the rows beyond that step."""
    with Path(path).open() as f:
        kept = drop_redone_episodes(csv.DictReader(f))
    if upto is not None:
        kept = [row for row in kept if int(row["timesteps"]) <= upto]
    return kept


def drop_redone_episodes(rows: Iterable[dict[str, str]]) -> list[dict[str, str]]:
    """Training rows without the episodes a resumed run logged again.

    A run killed after its last checkpoint has logged episodes that its resumed session
    logs again from that checkpoint on: wherever the step count falls back, the rows
    logged beyond it are dropped.
    """
    kept: list[dict[str, str]] = []
    for row in rows:
        step = int(row["timesteps"])
        while kept and int(kept[-1]["timesteps"]) > step:
            kept.pop()
        kept.append(row)
    return kept


def training_curve(run: str | Path, bin_steps: int = 100_000) -> dict[str, Any]:
    """Per ``bin_steps`` of env steps: episodes, success, held steps (of the episodes from
    the task's standard start; those from banked start states are left out); checkpoint
    times, and the run's seed and training sessions (each session's command and steps)."""
    if bin_steps < 1:
        raise ValueError(f"bin_steps must be a positive integer, got {bin_steps}")
    run = Path(run)
    path = run / "episodes.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{run}: no episodes.csv (not a training run?)")
    # Episodes from a banked start state (start_step >= 0) are not the task's episodes.
    rows = [row for row in episode_rows(path) if row.get("start_step") in (None, "", "-1")]
    bins: dict[int, list[dict[str, str]]] = {}
    for row in rows:
        bins.setdefault(int(row["timesteps"]) // bin_steps, []).append(row)
    curve = [
        _summary((index + 1) * bin_steps, episodes) for index, episodes in sorted(bins.items())
    ]
    objects = sorted({row["object"] for row in rows})
    if len(objects) > 1:
        for entry, (_, episodes) in zip(curve, sorted(bins.items()), strict=True):
            entry["per_object"] = {
                name: _summary(entry["steps_up_to"], mine)
                for name in objects
                if (mine := [e for e in episodes if e["object"] == name])
            }
    clock = run / "training.json"
    training = read_json(clock, "training log") if clock.is_file() else {}
    config = run / "config.json"
    seed = read_json(config, "run config").get("seed") if config.is_file() else None
    return {
        "run": str(run),
        "seed": seed,
        "bin_steps": bin_steps,
        "steps": training.get("steps"),
        "seconds": training.get("seconds"),
        "checkpoint_seconds": training.get("checkpoints", {}),
        "training_sessions": training.get("sessions", []),
        "curve": curve,
    }


def _summary(steps_up_to: int, episodes: list[dict[str, str]]) -> dict[str, Any]:
    held = [float(e["reward_success"]) for e in episodes]  # R_succ is 1 per held step
    distances = [float(e["final_affordance_distance"]) for e in episodes]
    distances = [d for d in distances if not math.isnan(d)]
    n = len(episodes)
    return {
        "steps_up_to": steps_up_to,
        "episodes": n,
        "success": sum(e["success"] == "True" for e in episodes) / n,
        "mean_held_steps": sum(held) / n,
        "episodes_holding_at_all": sum(h > 0 for h in held) / n,
        "mean_final_affordance_distance_m": sum(distances) / len(distances) if distances else None,
    }


CURVE_PANELS = {
    "mean_held_steps": "held steps per training episode",
    "success": "training episodes held to the end",
    "mean_final_affordance_distance_m": "final hand-affordance distance (m)",
}
"""What :func:`plot_training_curves` draws, one panel per curve field."""


def plot_training_curves(curves: dict[str, dict[str, Any]], path: str | Path) -> Path:
    """One line per run (``label -> training_curve(...)``) in each of :data:`CURVE_PANELS`,
    and a panel of evaluation success where curves carry ``evaluations`` (env steps as
    strings -> metrics, as ``graff curve --evaluate`` adds them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    evaluated = [c for c in curves.values() if c.get("evaluations")]
    panels = len(CURVE_PANELS) + bool(evaluated)
    fig, axes = plt.subplots(1, panels, figsize=(4.4 * panels, 3.6))
    for ax, (field_name, label) in zip(axes, CURVE_PANELS.items(), strict=False):
        for run_label, curve in curves.items():
            entries = curve["curve"]
            if len(entries) > 1 and entries[-1]["episodes"] < entries[-2]["episodes"] / 2:
                entries = entries[:-1]  # a run stopped early in its last bin: too few episodes
            points = [(e["steps_up_to"], e[field_name]) for e in entries]
            points = [(s, v) for s, v in points if v is not None]
            if points:
                steps, values = zip(*points, strict=True)
                ax.plot(steps, values, label=run_label)
        ax.set_xlabel(f"env steps (bins of {next(iter(curves.values()))['bin_steps']:,})")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if evaluated:
        ax = axes[-1]
        for run_label, curve in curves.items():
            evaluations = sorted((int(s), row) for s, row in curve.get("evaluations", {}).items())
            if evaluations:
                ax.plot(
                    [s for s, _ in evaluations],
                    [row["success"] for _, row in evaluations],
                    marker="o",
                    label=run_label,
                )
        episodes = sorted({row["episodes"] for c in evaluated for row in c["evaluations"].values()})
        ax.set_xlabel("env steps (checkpoints)")
        ax.set_ylabel(f"evaluation success ({'/'.join(map(str, episodes))} episodes)")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    for ax in axes:  # the legend on the first panel with lines
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
            break
    fig.tight_layout()
    return save_png(fig, path)
