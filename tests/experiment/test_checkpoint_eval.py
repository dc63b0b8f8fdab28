"""Evaluation success at every checkpoint of a run (graff curve --evaluate)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from graff.cli import main
from graff.evaluation.protocol import EvalConfig
from graff.experiment.checkpoint_eval import (
    evaluate_checkpoints,
    run_checkpoints,
    spaced_checkpoints,
    steps_to_success,
)
from graff.policy.config import TrainConfig
from graff.policy.train import train


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    run = tmp_path_factory.mktemp("run")
    config = TrainConfig.from_preset(
        "smoke", objects=("mug",), obs=("proprio", "distances"), ppo_n_envs=1,
        ppo_n_steps=64, ppo_total_steps=128, ppo_checkpoint_every=64,
    )  # fmt: skip
    train(config, run, progress=False)
    return run


def test_steps_to_success_is_the_first_checkpoint_at_the_level():
    evaluations = {300: {"success": 0.4}, 100: {"success": 0.0}, 200: {"success": 0.3}}
    assert steps_to_success(evaluations, 0.3) == 200
    assert steps_to_success(evaluations, 0.5) is None


def test_every_checkpoint_is_evaluated_once_and_cached(run, tmp_path):
    run = shutil.copytree(run, tmp_path / "run")  # its checkpoints get spoilt below
    steps = [step for step, _ in run_checkpoints(run)]
    assert steps == [64, 128]
    config = EvalConfig(episodes=1, stability=False)
    first = evaluate_checkpoints(run, config)
    assert sorted(first) == steps and all(row["episodes"] == 1 for row in first.values())
    for _, checkpoint in run_checkpoints(run):
        checkpoint.write_bytes(b"not a policy")  # a second pass must not load it again
    assert evaluate_checkpoints(run, config) == first
    for suffix in (".zip", ".pkl"):  # a resume folder keeps only the newest checkpoint
        (run / "checkpoints" / f"step_{64:012d}{suffix}").unlink()
    assert evaluate_checkpoints(run, config) == first  # the cached evaluation still counts
    with pytest.raises(ValueError, match="zip"):  # other settings: evaluated, so it is read
        evaluate_checkpoints(run, EvalConfig(episodes=2, stability=False))


def test_curve_cli_reports_evaluations_and_steps_to_thirty_percent(run, tmp_path, capsys):
    out = tmp_path / "curve.json"
    argv = ["curve", str(run), "--evaluate", "1", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    saved = json.loads(out.read_text())
    assert list(saved["evaluations"]) == ["64", "128"]
    assert saved["evaluations"]["64"]["episodes"] == 1
    assert "steps_to_30pct_success" in saved  # an untrained policy: None
    assert saved["steps_to_30pct_success"] is None
    assert "steps_to_30pct_success: not reached" in capsys.readouterr().out
    plot = tmp_path / "c.png"
    assert main(["curve", str(run), "--evaluate", "1", "--no-progress", "--plot", str(plot)]) == 0
    assert plot.stat().st_size > 1000


@pytest.mark.slow
def test_curve_cli_plots_saved_curves_beside_runs(run, tmp_path, capsys):
    out, png = tmp_path / "curve.json", tmp_path / "curves.png"
    assert main(["curve", str(run), "--evaluate", "1", "--no-progress", "--out", str(out)]) == 0
    argv = ["curve", str(out), str(run), "--evaluate", "1", "--no-progress", "--plot", str(png)]
    assert main(argv) == 0  # the saved curve is plotted as it is, the run evaluated (cached)
    assert png.stat().st_size > 10_000
    bad = tmp_path / "other.json"
    bad.write_text('{"success": 0.5}')
    assert main(["curve", str(bad)]) != 0
    assert "not a curve written by graff curve --out" in capsys.readouterr().err


def test_spaced_checkpoints_keep_the_first_past_each_multiple():
    checkpoints = [
        (s, Path(f"step_{s}.zip")) for s in (253952, 503808, 1003520, 1253376, 2002944, 2252800)
    ]
    kept = [step for step, _ in spaced_checkpoints(checkpoints, every=1_000_000)]
    assert kept == [1003520, 2002944]
    assert spaced_checkpoints(checkpoints, None) == checkpoints
    with pytest.raises(ValueError, match="positive"):
        spaced_checkpoints(checkpoints, 0)


def test_evaluate_every_needs_evaluate(tmp_path, capsys):
    assert main(["curve", str(tmp_path), "--evaluate-every", "1000000"]) != 0
    assert "--evaluate-every needs --evaluate" in capsys.readouterr().err
