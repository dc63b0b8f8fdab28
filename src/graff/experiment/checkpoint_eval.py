"""Evaluation success against env steps: every checkpoint of a run through the protocol.

Training success (``graff curve``) is measured on the stochastic policy while it learns;
the paper's curves and its sample-efficiency figure (env steps to 30 % success) are about
the policy itself. :func:`evaluate_checkpoints` runs the evaluation protocol on each saved
checkpoint of a run (deterministic actions, yaws spread evenly over each object's range)
and caches each result in the run's ``evaluations/`` folder, so a curve can be redrawn, or
extended as the run goes on, without evaluating a checkpoint twice.
"""

from __future__ import annotations

import re
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from graff.evaluation.protocol import EvalConfig, evaluate
from graff.experiment.policies import policy_factory
from graff.io import read_json, write_json
from graff.policy.folder import require_stage1

CHECKPOINT_NAME = re.compile(r"step_(\d+)\.zip")

SUCCESS_LEVEL = 0.30
"""The success level of the paper's sample-efficiency figure (env steps to 30 % success)."""

STEPS_TO_SUCCESS_KEY = f"steps_to_{100 * SUCCESS_LEVEL:.0f}pct_success"
"""Where ``graff curve --evaluate`` reports :func:`steps_to_success` at :data:`SUCCESS_LEVEL`."""


def run_checkpoints(run: str | Path) -> list[tuple[int, Path]]:
    """A run's saved checkpoints as (env steps, path), in step order."""
    folder = Path(run) / "checkpoints"
    if not folder.is_dir():
        raise FileNotFoundError(f"{run}: no checkpoints/ folder (not a training run?)")
    found = [
        (int(match.group(1)), path)
        for path in folder.glob("step_*.zip")
        if (match := CHECKPOINT_NAME.fullmatch(path.name))
    ]
    return sorted(found)


def spaced_checkpoints(
    checkpoints: list[tuple[int, Path]], every: int | None
) -> list[tuple[int, Path]]:
    """The first of ``checkpoints`` (in step order) at or past each multiple of ``every``
    env steps; all of them when ``every`` is None."""
    if every is None:
        return checkpoints
    if every < 1:
        raise ValueError(f"every must be a positive number of env steps, got {every}")
    kept, threshold = [], every
    for step, path in checkpoints:
        if step >= threshold:
            kept.append((step, path))
            threshold = (step // every + 1) * every
    return kept


def evaluate_checkpoints(
    run: str | Path,
    config: EvalConfig,
    objects: list[str] | None = None,
    progress: bool = False,
    workers: int = 1,
    every: int | None = None,
) -> dict[int, dict[str, Any]]:
    """The protocol's mean metrics for each checkpoint of ``run`` (env steps -> metrics),
    the episodes in ``workers`` processes; ``every``: only the first checkpoint at or past
    each multiple of ``every`` env steps (a long run's curve at a fraction of the cost).

    Objects default to the run's training objects. Results are cached in
    ``RUN/evaluations/`` under a name holding the step, the episode count and the seed; a
    cached file made with other settings is evaluated again. A cached result whose
    checkpoint file is gone (a run folder that keeps only its newest checkpoint) still
    counts. A run on predicted points whose Stage I checkpoint is absent is refused before
    its first evaluation.
    """
    run = Path(run)
    cache = run / "evaluations"
    settings = {"config": asdict(config), "objects": objects}
    results: dict[int, dict[str, Any]] = {}
    for step, checkpoint in spaced_checkpoints(run_checkpoints(run), every):
        path = cache / f"step_{step:012d}_{config.episodes}ep_seed{config.seed}.json"
        if path.is_file():
            saved = read_json(path, "checkpoint evaluation")
            if {k: saved.get(k) for k in settings} == settings:
                results[step] = saved["mean"]
                continue
        make_policy, trained = policy_factory(str(checkpoint))
        require_stage1(run, trained)
        names = objects or list(trained.get("object", ["mug"]))
        evaluation = evaluate(make_policy, names, trained, config, progress, workers=workers)
        result = evaluation.to_json()
        write_json(path, {**settings, "checkpoint": str(checkpoint), "mean": result["mean"],
                          "per_object": result["per_object"]})  # fmt: skip
        results[step] = result["mean"]
    pattern = re.compile(rf"step_(\d+)_{config.episodes}ep_seed{config.seed}\.json")
    for path in cache.glob("step_*.json") if cache.is_dir() else []:
        match = pattern.fullmatch(path.name)
        if match and int(match.group(1)) not in results:
            saved = read_json(path, "checkpoint evaluation")
            if {k: saved.get(k) for k in settings} == settings:
                results[int(match.group(1))] = saved["mean"]
    return dict(sorted(results.items()))


def samples_to_level(curve: tuple[np.ndarray, np.ndarray], level: float) -> float | None:
    """First step of ``(steps, success)`` at which success reaches ``level`` (None if never)."""
    steps, success = curve
    reached = np.flatnonzero(success >= level)
    return float(steps[reached[0]]) if len(reached) else None


def steps_to_success(evaluations: dict[int, dict[str, Any]], level: float) -> int | None:
    """The env steps of the first checkpoint whose evaluation success reaches ``level``."""
    ordered = sorted(evaluations.items())
    steps = np.array([step for step, _ in ordered])
    success = np.array([row["success"] for _, row in ordered])
    reached = samples_to_level((steps, success), level)
    return None if reached is None else int(reached)
