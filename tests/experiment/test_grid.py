"""Experiment grids: validation, local and Ray execution, resuming, and the report."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import pytest

from graff.experiment.grid import GridError, GridSpec, run_grid
from graff.experiment.report import write_report

TINY = {
    "name": "tiny",
    "methods": ["none", "expert"],
    "seeds": [0],
    "conditions": ["clean", "noisy"],
    "objects": ["mug"],
    "eval_objects": {"seen": ["mug"], "novel": ["saucepan"]},
    "train": {"preset": "smoke", "steps": 256, "obs": ["proprio", "distances"], "n_envs": 1},
    "eval": {"episodes": 1},
    "robustness": {
        "mass_ratios": [0.5, 1.0],
        "scale_ratios": [1.0],
        "episodes": 1,
        "methods": ["expert"],
    },
}


@pytest.mark.parametrize(
    "change, message",
    [
        ({"colour": "red"}, "unknown keys ['colour']"),
        ({"methods": ["graff", "magic"]}, "methods must be from"),
        ({"conditions": ["windy"]}, "unknown conditions ['windy']"),
        ({"train": {"presett": "cpu"}}, "train: unknown keys ['presett']"),
    ],
)
def test_bad_grid_files_are_rejected(change, message):
    with pytest.raises(GridError, match=message.replace("[", r"\[").replace("]", r"\]")):
        GridSpec.from_dict({**TINY, **change})


def test_missing_grid_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="grid file not found"):
        GridSpec.from_file(tmp_path / "nope.yaml")


def test_a_misspelt_object_fails_before_any_cell_runs(tmp_path):
    spec = GridSpec.from_dict({**TINY, "eval_objects": {"seen": ["mug"], "novel": ["axxe"]}})
    with pytest.raises(ValueError, match="unknown object 'axxe'"):
        run_grid(spec, tmp_path / "grid")
    assert not (tmp_path / "grid").exists()


@pytest.fixture(scope="module")
def tiny_grid(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("grid")
    run_grid(GridSpec.from_dict(TINY), out)
    return out


def _rows(out: Path) -> list[dict]:
    with (out / "results.csv").open() as f:
        return list(csv.DictReader(f))


def test_grid_collects_every_cell(tiny_grid):
    rows = _rows(tiny_grid)
    cells = {(r["method"], r["condition"], r["split"], r["object"]) for r in rows}
    assert len(rows) == len(cells) == 2 * 2 * 2
    for row in rows:
        assert 0.0 <= float(row["success"]) <= 1.0 and float(row["episodes"]) == 1
        assert float(row["stability"]) <= float(row["success"])
    expert = [r for r in rows if r["method"] == "expert"]
    assert sum(float(r["success"]) for r in expert) > 0  # the scripted expert grasps
    assert (tiny_grid / "runs" / "none-s0" / "model.zip").is_file()
    assert (tiny_grid / "robustness" / "expert.json").is_file()


def test_interrupted_grid_resumes_without_redoing_cells(tiny_grid):
    evals = sorted((tiny_grid / "evals").glob("*.json"))
    removed = evals[0]
    removed.unlink()
    mtimes = {p: p.stat().st_mtime_ns for p in evals[1:]}
    model = tiny_grid / "runs" / "none-s0" / "model.zip"
    model_mtime = model.stat().st_mtime_ns
    run_grid(GridSpec.from_dict(TINY), tiny_grid)
    assert removed.is_file()
    assert all(p.stat().st_mtime_ns == t for p, t in mtimes.items())
    assert model.stat().st_mtime_ns == model_mtime


def test_report_has_every_figure(tiny_grid):
    report = write_report(
        tiny_grid, videos=False, extra_sections=["## Stage I: affordance anticipation", ""]
    )
    text = report.read_text()
    assert text.index("## Stage I") < text.index("## Results")
    folder = report.parent
    for name in (
        "bars_clean.png",
        "bars_noisy.png",
        "training_curves.png",
        "robustness_expert.png",
    ):
        assert (folder / name).is_file() and f"({name})" in text
    assert "| expert | clean | seen |" in text and "| none | noisy | novel |" in text


@pytest.mark.slow
def test_report_shows_a_video_of_each_method(tiny_grid, tmp_path):
    report = write_report(tiny_grid, folder=tmp_path / "report")
    text = report.read_text()
    videos = sorted((report.parent / "videos").glob("*.mp4"))
    assert len(videos) == 4 and all(v.stat().st_size > 10_000 for v in videos)
    assert text.count("**success**") + text.count("**failure**") == 4
    shown = [float(yaw) for yaw in re.findall(r"on mug at yaw (\d+)°", text)]
    assert shown == [180.0, 360.0] * 2  # the protocol's yaws over the mug's own range


@pytest.mark.slow
def test_grid_runs_on_a_local_ray_instance(tmp_path):
    ray = pytest.importorskip("ray")
    spec = GridSpec.from_dict(
        {**TINY, "methods": ["expert"], "conditions": ["clean"], "robustness": {}}
    )
    try:
        run_grid(spec, tmp_path, address="local")
    finally:
        ray.shutdown()
    rows = _rows(tmp_path)
    assert {r["object"] for r in rows} == {"mug", "saucepan"}
    local = {(r["object"], r["success"]) for r in _rows(_local_expert_only(tmp_path))}
    assert {(r["object"], r["success"]) for r in rows} == local  # same results as local


def _local_expert_only(tmp_path: Path) -> Path:
    out = tmp_path / "local"
    spec = GridSpec.from_dict(
        {**TINY, "methods": ["expert"], "conditions": ["clean"], "robustness": {}}
    )
    run_grid(spec, out)
    return out
