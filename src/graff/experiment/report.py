"""Figures and a Markdown report for an experiment grid.

From a grid's output folder (see :mod:`graff.experiment.grid`) this writes, under
``report/``: bars of success / stability / functionality per method for seen and novel
objects (as the paper's Fig. 4), training curves of success against samples with the
samples-to-:data:`SUCCESS_LEVEL` ratio between methods, the mass x scale robustness surface
(Fig. 5), videos (MP4 and GIF) of chosen episodes, and ``report.md`` gathering them.
"""

from __future__ import annotations

import csv
import logging
from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from graff.experiment.checkpoint_eval import SUCCESS_LEVEL, samples_to_level
from graff.io import atomic_write, read_json, save_png

if TYPE_CHECKING:
    from graff.sim.grasp_env import GraspEnv

logger = logging.getLogger(__name__)

METRICS = ("success", "stability", "functionality")
"""The evaluation metrics the report tabulates."""
CURVE_WINDOW = 20
"""Episodes in the rolling mean of the training success curve."""


# ------------------------------------------------------------------ tables
def read_results(out: Path) -> list[dict[str, Any]]:
    path = out / "results.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no grid results (run graff experiment first)")
    with path.open() as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        for key in (*METRICS, "final_affordance_distance", "episodes"):
            # A metric that was not measured (functionality over no success) is empty: NaN.
            row[key] = float(row[key]) if row[key] not in ("", "None") else float("nan")
        row["seed"] = int(row["seed"])
    return rows


def aggregate(rows: list[dict[str, Any]]) -> dict[tuple[str, str, str], dict[str, tuple]]:
    """(method, condition, split) -> metric -> (mean, std) over seeds of per-seed means."""
    per_seed: dict[tuple, dict[int, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        per_seed[(row["method"], row["condition"], row["split"])][row["seed"]].append(row)
    table = {}
    for key, seeds in per_seed.items():
        stats = {}
        for metric in (*METRICS, "final_affordance_distance"):
            means = [_nanmean([r[metric] for r in group]) for group in seeds.values()]
            stats[metric] = (_nanmean(means), _nanstd(means), len(means))
        table[key] = stats
    return table


def _nanmean(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def _nanstd(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.std(finite)) if finite else float("nan")


def percent_cell(mean: float, std: float) -> str:
    """``mean ± std`` in percent, or '-' for a metric that was not measured."""
    if not np.isfinite(mean):
        return "-"
    return f"{100 * mean:.1f} ± {100 * std:.1f}"


# ----------------------------------------------------------------- figures
def plot_bars(table: dict, condition: str, path: Path) -> Path:
    """Success / stability / functionality per method, one panel per split."""
    splits = sorted({split for (_, c, split) in table if c == condition})
    methods = list(dict.fromkeys(m for (m, c, _) in table if c == condition))
    fig, axes = plt.subplots(1, len(splits), figsize=(4.5 * len(splits), 3.4), squeeze=False)
    width = 0.8 / len(methods)
    for ax, split in zip(axes[0], splits, strict=True):
        for i, method in enumerate(methods):
            stats = table.get((method, condition, split))
            if stats is None:
                continue
            means = [100 * stats[m][0] for m in METRICS]
            stds = [100 * stats[m][1] for m in METRICS]
            x = np.arange(len(METRICS)) + (i - (len(methods) - 1) / 2) * width
            ax.bar(x, means, width, yerr=stds, capsize=3, label=method)
        ax.set_xticks(np.arange(len(METRICS)), METRICS)
        ax.set_ylim(0, 100)
        ax.set_ylabel("%")
        ax.set_title(f"{split} objects ({condition})")
    axes[0][0].legend(fontsize=8)
    return _save(fig, path)


CURVE_COLUMNS = {
    "success": "training success % (rolling {window} episodes)",
    "final_affordance_distance": "final hand-affordance distance (m)",
}
"""episodes.csv columns drawn as training curves, with their axis labels."""


def training_curves(
    out: Path, methods: list[str], column: str = "success"
) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """Per method, per seed: (timesteps, rolling mean of ``column``) from each episodes.csv.

    ``success`` is a 0/1 flag; ``final_affordance_distance`` is in metres (episodes without
    a value, e.g. objects without a contact map, are left out).
    """
    curves: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for method in methods:
        for run in sorted((out / "runs").glob(f"{method}-s*")):
            path = run / "episodes.csv"
            if not path.is_file():
                continue
            with path.open() as f:
                rows = list(csv.DictReader(f))
            if column == "success":
                values = [float(r["success"] == "True") for r in rows]
                steps = [int(r["timesteps"]) for r in rows]
            else:
                kept = [r for r in rows if r[column] not in ("", "nan")]
                values = [float(r[column]) for r in kept]
                steps = [int(r["timesteps"]) for r in kept]
            if not values:
                continue
            window = min(CURVE_WINDOW, len(values))
            rolling = np.convolve(values, np.ones(window) / window, mode="valid")
            curves.setdefault(method, []).append((np.array(steps[window - 1 :]), rolling))
    return curves


def plot_curves(out: Path, methods: list[str], path: Path) -> tuple[Path, dict[str, float | None]]:
    """Success and final hand-affordance distance against samples (mean ± std over seeds);
    returns the samples each method needed to reach :data:`SUCCESS_LEVEL` training success."""
    fig, axes = plt.subplots(1, len(CURVE_COLUMNS), figsize=(11, 3.4))
    to_level: dict[str, float | None] = {}
    for ax, (column, label) in zip(axes, CURVE_COLUMNS.items(), strict=True):
        curves = training_curves(out, methods, column)
        scale = 100.0 if column == "success" else 1.0
        for method, runs in curves.items():
            grid = np.linspace(0, max(s[-1] for s, _ in runs), 100)
            values = scale * np.array([np.interp(grid, s, v) for s, v in runs])
            mean, std = values.mean(axis=0), values.std(axis=0)
            ax.plot(grid, mean, label=f"{method} ({len(runs)} seeds)")
            if len(runs) > 1:
                ax.fill_between(grid, mean - std, mean + std, alpha=0.2)
            if column == "success":
                hits = [samples_to_level(r, SUCCESS_LEVEL) for r in runs]
                reached = [h for h in hits if h is not None]
                to_level[method] = float(np.mean(reached)) if len(reached) == len(hits) else None
        if not curves:
            ax.text(0.5, 0.5, "no finished episode yet", ha="center", transform=ax.transAxes)
        if column == "success":
            ax.axhline(100 * SUCCESS_LEVEL, color="grey", lw=0.8, ls="--")
            ax.set_ylim(0, 100)
        ax.set_xlabel("environment steps (samples)")
        ax.set_ylabel(label.format(window=CURVE_WINDOW))
        if curves:
            ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path), to_level


def plot_robustness(rows: list[dict[str, Any]], method: str, path: Path) -> Path:
    """Success over the mass x scale grid as a heat map (the paper's Fig. 5)."""
    masses = sorted({r["mass_ratio"] for r in rows})
    scales = sorted({r["scale_ratio"] for r in rows})
    grid = np.full((len(masses), len(scales)), np.nan)
    for r in rows:
        grid[masses.index(r["mass_ratio"]), scales.index(r["scale_ratio"])] = 100 * r["success"]
    fig, ax = plt.subplots(figsize=(4.2, 3.4))
    image = ax.imshow(grid, origin="lower", vmin=0, vmax=100, cmap="viridis", aspect="auto")
    for (i, j), value in np.ndenumerate(grid):
        ax.text(j, i, f"{value:.0f}", ha="center", va="center", color="w", fontsize=8)
    ax.set_xticks(range(len(scales)), [f"{s:g}" for s in scales])
    ax.set_yticks(range(len(masses)), [f"{m:g}" for m in masses])
    ax.set_xlabel("scale s/s0")
    ax.set_ylabel("mass m/m0")
    ax.set_title(f"{method}: success %")
    fig.colorbar(image, ax=ax)
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    return save_png(fig, path)


# ------------------------------------------------------------------- videos
def record_videos(
    out: Path, methods: list[str], obj: str, folder: Path, episodes: int = 2
) -> list[dict]:
    """One MP4 + GIF per episode for each method's seed-0 policy (successes and failures)."""
    import gymnasium as gym

    from graff.evaluation.protocol import protocol_yaws
    from graff.experiment.grid import METHODS, run_name
    from graff.experiment.policies import policy_factory
    from graff.sim.video import record_episode

    videos = []
    for method in methods:
        source = "expert" if METHODS[method] is None else str(out / "runs" / run_name(method, 0))
        if source != "expert" and not Path(source, "model.zip").is_file():
            continue
        make_policy, options = policy_factory(source)
        options = {k: v for k, v in options.items() if k != "object"}
        env = gym.make("graff/Grasp-v0", object=obj, render_mode="rgb_array", **options)
        policy = make_policy(env)
        asset = cast("GraspEnv", env.unwrapped).asset
        yaws = protocol_yaws(asset, episodes, options.get("yaw_range_deg"))
        for k, yaw in enumerate(yaws):
            stem = folder / "videos" / f"{method}-{obj}-{k}"
            files = [stem.with_suffix(".mp4"), stem.with_suffix(".gif")]
            summary = record_episode(env, policy, files, seed=k, yaw=yaw)
            outcome = "success" if summary["held_last_50"] else "failure"
            videos.append(
                {
                    "method": method,
                    "object": obj,
                    "yaw": float(yaw),
                    "outcome": outcome,
                    "mp4": f"videos/{stem.name}.mp4",
                    "gif": f"videos/{stem.name}.gif",
                }
            )
        env.close()
    return videos


# ------------------------------------------------------------------- report
def write_report(
    out: str | Path,
    videos: bool = True,
    extra_sections: list[str] | None = None,
    folder: str | Path | None = None,
) -> Path:
    """Write ``report.md`` with every figure for the grid in ``out``.

    Args:
        folder: where the report and its figures go (default ``out/report``).
        extra_sections: Markdown lines inserted before the grid's results.
    """
    out = Path(out)
    grid = read_json(out / "grid.json", "grid description")
    rows = read_results(out)
    table = aggregate(rows)
    folder = Path(folder) if folder is not None else out / "report"
    methods = list(grid["methods"])
    lines = [
        f"# graff experiment report: {grid['name']}",
        "",
        f"Methods {', '.join(methods)}; seeds {grid['seeds']}; conditions "
        f"{', '.join(grid['conditions'])}; training objects {', '.join(grid['objects'])}.",
        "",
        *(extra_sections or []),
        "## Results (mean ± std over seeds)",
        "",
        "| method | condition | split | success % | stability % | functionality % | "
        "final aff. dist. (m) | seeds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (method, condition, split), stats in sorted(table.items()):
        cells = [percent_cell(stats[m][0], stats[m][1]) for m in METRICS]
        dist = stats["final_affordance_distance"]
        lines.append(
            f"| {method} | {condition} | {split} | {' | '.join(cells)} | "
            f"{dist[0]:.3f} ± {dist[1]:.3f} | {dist[2]} |"
        )
    lines += ["", "## Success, stability, functionality per method", ""]
    for condition in grid["conditions"]:
        figure = plot_bars(table, condition, folder / f"bars_{condition}.png")
        lines.append(f"![bars {condition}]({figure.name})")
    trained = [m for m in methods if (out / "runs" / f"{m}-s{grid['seeds'][0]}").is_dir()]
    if trained:
        figure, to_level = plot_curves(out, trained, folder / "training_curves.png")
        lines += [
            "",
            "## Training curves",
            "",
            f"![training curves]({figure.name})",
            "",
            f"Samples to {100 * SUCCESS_LEVEL:.0f} % training success:",
            "",
        ]
        for method, steps in to_level.items():
            lines.append(f"- {method}: {'not reached' if steps is None else f'{steps:,.0f}'}")
        lines += ["", _efficiency_sentence(to_level)]
    robustness = (
        sorted((out / "robustness").glob("*.json")) if (out / "robustness").is_dir() else []
    )
    if robustness:
        lines += ["", "## Robustness to mass and scale", ""]
        for path in robustness:
            data = read_json(path, "robustness result")
            figure = plot_robustness(
                data["grid"], data["method"], folder / f"robustness_{path.stem}.png"
            )
            lines.append(f"![robustness {data['method']}]({figure.name})")
    if videos:
        first_object = next(iter(grid["eval_objects"].values()))[0]
        clips = record_videos(out, methods, first_object, folder)
        lines += ["", "## Episodes", ""]
        for clip in clips:
            lines.append(
                f"- {clip['method']} on {clip['object']} at yaw {clip['yaw']:.0f}°: "
                f"**{clip['outcome']}** ([MP4]({clip['mp4']}))  \n"
                f"  ![{clip['method']}]({clip['gif']})"
            )
    text = "\n".join(lines) + "\n"
    return atomic_write(folder / "report.md", lambda tmp: tmp.write_text(text))


def _efficiency_sentence(to_level: dict[str, float | None]) -> str:
    graff_steps = to_level.get("graff")
    others = {m: s for m, s in to_level.items() if m != "graff"}
    if graff_steps is None:
        return (
            f"GRAFF did not reach {100 * SUCCESS_LEVEL:.0f} % training success in this budget, "
            "so the paper's sample-efficiency ratio (about 3x) cannot be measured here."
        )
    parts = []
    for method, steps in others.items():
        parts.append(
            f"{method}: not reached"
            if steps is None
            else f"{method} needs {steps / graff_steps:.1f}x GRAFF's samples"
        )
    return "Relative to GRAFF: " + "; ".join(parts) + "."
