"""Success against each episode's start yaw, from any episodes table graff writes.

Evaluation (``graff evaluate --out``), the expert (``graff expert run --out``) and training
runs (``episodes.csv``) all log one row per episode with its object, start yaw and success;
:func:`success_by_yaw` bins those rows over the yaw range, so that a policy that grasps
one side of an object's range and not the other shows it.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from graff.io import save_png
from graff.policy.curve import drop_redone_episodes

REQUIRED_COLUMNS = ("object", "yaw", "success")


def read_episodes(path: str | Path, after: int | None = None) -> list[dict[str, str]]:
    """The episode rows of a CSV or of a run folder's ``episodes.csv``.

    ``after``: keep training episodes logged after that many env steps (training tables
    only; a resumed run's repeated episodes are dropped as in :func:`drop_redone_episodes`).
    """
    path = Path(path)
    if path.is_dir():
        path = path / "episodes.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no episodes table")
    with path.open() as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames or []
        missing = [c for c in REQUIRED_COLUMNS if c not in header]
        if missing:
            columns = ", ".join(missing)
            raise ValueError(f"{path}: no {columns} column (written before graff logged yaws?)")
        training = "timesteps" in header
        if after is not None and not training:
            raise ValueError(f"{path}: --after needs a training run's episodes.csv (no timesteps)")
        rows = drop_redone_episodes(reader) if training else list(reader)
    if after is not None:
        rows = [r for r in rows if int(r["timesteps"]) > after]
    return [r for r in rows if r["yaw"] != ""]


def success_by_yaw(
    rows: Sequence[dict[str, str]],
    bins: int = 10,
    yaw_range: tuple[float, float] | None = None,
    object_name: str | None = None,
) -> dict[str, Any]:
    """Episodes, success rate and mean held streak per equal-width bin of start yaw.

    ``yaw_range`` defaults to the yaws' span rounded outwards to 10 degrees; an empty bin
    has ``success`` None. Rows of several objects need ``object_name``.
    """
    if bins < 1:
        raise ValueError(f"bins must be a positive integer, got {bins}")
    objects = sorted({r["object"] for r in rows})
    if object_name is None and len(objects) > 1:
        raise ValueError(f"episodes of several objects {objects}: choose one with --object")
    name = object_name or (objects[0] if objects else None)
    mine = [r for r in rows if r["object"] == name]
    if not mine:
        raise ValueError(f"no episodes of {name!r} (objects here: {objects})")
    yaws = [float(r["yaw"]) for r in mine]
    if yaw_range is None:
        start = math.floor(min(yaws) / 10) * 10
        yaw_range = (start, max(math.ceil(max(yaws) / 10) * 10, start + 10))
    low, high = yaw_range
    if not high > low:
        raise ValueError(f"empty yaw range {yaw_range}")
    width = (high - low) / bins
    grouped: list[list[dict[str, str]]] = [[] for _ in range(bins)]
    for yaw, row in zip(yaws, mine, strict=True):
        if low <= yaw <= high:
            grouped[min(int((yaw - low) / width), bins - 1)].append(row)
    table = []
    for index, episodes in enumerate(grouped):
        successes = [r["success"] == "True" for r in episodes]
        held = [float(r["held_steps"]) for r in episodes if r.get("held_steps", "") != ""]
        table.append(
            {
                "yaw_low": low + index * width,
                "yaw_high": low + (index + 1) * width,
                "episodes": len(episodes),
                "success": sum(successes) / len(episodes) if episodes else None,
                "mean_held_steps": sum(held) / len(held) if held else None,
            }
        )
    return {"object": name, "yaw_range": [low, high], "episodes": len(mine), "bins": table}


def plot_success_by_yaw(tables: dict[str, dict[str, Any]], path: str | Path) -> Path:
    """Success against start yaw, one line per table (``label -> success_by_yaw(...)``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for label, table in tables.items():
        points = [
            ((b["yaw_low"] + b["yaw_high"]) / 2, b["success"])
            for b in table["bins"]
            if b["success"] is not None
        ]
        if points:
            centres, values = zip(*points, strict=True)
            ax.plot(centres, values, marker="o", label=f"{label} ({table['episodes']} ep)")
    names = sorted({t["object"] for t in tables.values()})
    ax.set_xlabel(f"start yaw of the {', '.join(names)} (degrees)")
    ax.set_ylabel("success (held for the last 50 steps)")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_png(fig, path)
