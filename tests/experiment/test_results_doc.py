"""docs/results.md is rendered from results/*.json, commands included."""

from __future__ import annotations

import json

from graff.cli import main


def test_results_doc_shows_each_file_with_its_command(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    evaluation = {
        "command": "graff evaluate runs/g --episodes 100 --out x",
        "per_object": {
            "mug": {"episodes": 100, "success": 0.83, "stability": 0.5, "functionality": None}
        },
        "mean": {"episodes": 100, "success": 0.83, "stability": 0.5, "functionality": None},
    }
    (results / "graff_mug.json").write_text(json.dumps(evaluation))
    with_reasons = {**evaluation, "failures": {"mug": {"knocked": 12, "slip": 5}}}
    (results / "graff_mug_reasons.json").write_text(json.dumps(with_reasons))
    (results / "bench.json").write_text(json.dumps({"command": "graff bench", "env": {"raw": 1.5}}))
    bins = [{"yaw_low": 180.0, "yaw_high": 270.0, "success": 0.9},
            {"yaw_low": 270.0, "yaw_high": 360.0, "success": None}]  # fmt: skip
    by_yaw = {"command": "graff yaws e.csv", "tables": {"policy": {"object": "mug", "bins": bins}}}
    (results / "by_yaw.json").write_text(json.dumps(by_yaw))
    symmetry = {"command": "graff objects symmetry", "symmetry": {
        "cup": {"yaw_range_deg": [180, 360], "yaw_symmetry_error_cm": 0.06, "yaw_blind_iou": 0.254},
        "box": {"yaw_range_deg": [0, 360], "yaw_symmetry_error_cm": 2.5, "yaw_blind_iou": None},
    }}  # fmt: skip
    (results / "symmetry.json").write_text(json.dumps(symmetry))
    out = tmp_path / "results.md"
    assert main(["results", "--results", str(results), "--out", str(out)]) == 0
    text = out.read_text()
    assert "## graff_mug" in text and "`graff evaluate runs/g --episodes 100 --out x`" in text
    assert "| mug | 100 | 83 | 50 | - |\n" in text
    assert "| mug | 100 | 83 | 50 | - | knocked 12, slip 5 |" in text
    assert "| **mean** | 100 | 83 | 50 | - | - |" in text
    assert "## bench" in text and "| raw | 1.5 |" in text
    assert "| start yaw ° | policy: success % |" in text
    assert "| 180-270 | 90 |" in text and "| 270-360 | - |" in text
    assert "| cup | 180-360 | 0.06 | 0.254 |" in text and "| box | 0-360 | 2.50 | - |" in text


def test_results_doc_shows_the_optional_metrics_a_file_measured(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    row = {"episodes": 20, "success": 0.5, "stability": 0.4, "functionality": 1.0,
           "contact_on_affordance": 0.25, "affordance_point_error": 0.0042,
           "affordance_region_miss": None}  # fmt: skip
    evaluation = {"command": "graff evaluate p", "per_object": {"mug": row}, "mean": row}
    (results / "predicted.json").write_text(json.dumps(evaluation))
    out = tmp_path / "results.md"
    assert main(["results", "--results", str(results), "--out", str(out)]) == 0
    text = out.read_text()
    assert "| contact on region % | points off region mm |" in text
    assert "region missed" not in text  # measured by no row
    assert "| mug | 20 | 50 | 40 | 100 | 25 | 4 |" in text


def test_no_results_is_an_error(tmp_path, capsys):
    assert main(["results", "--results", str(tmp_path), "--out", str(tmp_path / "r.md")]) == 2
    assert "no results/*.json" in capsys.readouterr().err
