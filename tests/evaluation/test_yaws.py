import csv
import json

import pytest

from graff.cli import main
from graff.evaluation.yaws import read_episodes, success_by_yaw


def _rows(yaws, successes, name="mug"):
    return [
        {"object": name, "yaw": str(y), "success": str(s), "held_steps": "60" if s else "0"}
        for y, s in zip(yaws, successes, strict=True)
    ]


def test_success_is_binned_over_the_yaw_span():
    rows = _rows([180, 200, 250, 269, 271, 360], [True, True, False, True, False, False])
    table = success_by_yaw(rows, bins=2)
    assert table["yaw_range"] == [180, 360] and table["episodes"] == 6
    low, high = table["bins"]
    assert (low["episodes"], low["success"], low["mean_held_steps"]) == (4, 0.75, 45.0)
    assert (high["episodes"], high["success"]) == (2, 0.0)  # 360 falls in the last bin


def test_an_empty_bin_reports_no_success_rather_than_zero():
    table = success_by_yaw(_rows([181, 185], [True, False]), bins=3, yaw_range=(180, 360))
    assert [b["success"] for b in table["bins"]] == [0.5, None, None]


def test_several_objects_need_a_choice():
    rows = _rows([190], [True]) + _rows([10], [False], name="knife")
    with pytest.raises(ValueError, match=r"several objects .*--object"):
        success_by_yaw(rows)
    assert success_by_yaw(rows, object_name="knife")["bins"][0]["success"] == 0.0
    with pytest.raises(ValueError, match="no episodes of 'pan'"):
        success_by_yaw(rows, object_name="pan")


def _write(path, fields, rows):
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def test_training_tables_keep_the_episodes_after_a_step(tmp_path):
    fields = ["timesteps", "env", "object", "yaw", "success", "held_steps"]
    rows = [
        {"timesteps": t, "env": 0, "object": "mug", "yaw": 200 + t, "success": t > 20,
         "held_steps": 0}
        for t in (10, 20, 30, 40)
    ]  # fmt: skip
    _write(tmp_path / "episodes.csv", fields, rows)
    assert [r["timesteps"] for r in read_episodes(tmp_path, after=20)] == ["30", "40"]
    assert success_by_yaw(read_episodes(tmp_path, after=20))["bins"][0]["success"] == 1.0
    old = tmp_path / "old"
    old.mkdir()
    _write(old / "episodes.csv", ["timesteps", "object", "success"], [])
    with pytest.raises(ValueError, match="no yaw column"):
        read_episodes(old)
    evaluation = tmp_path / "eval.csv"
    _write(evaluation, ["object", "yaw", "success"], [])
    with pytest.raises(ValueError, match="--after needs a training run"):
        read_episodes(evaluation, after=5)


def test_cli_prints_writes_and_plots(tmp_path, capsys):
    _write(
        tmp_path / "episodes.csv",
        ["object", "yaw", "success", "held_steps"],
        _rows([180, 270, 360], [True, False, False]),
    )
    out, plot = tmp_path / "yaws.json", tmp_path / "yaws.png"
    code = main(["yaws", str(tmp_path), "--bins", "2", "--labels", "policy",
                 "--out", str(out), "--plot", str(plot)])  # fmt: skip
    assert code == 0 and "policy: mug, 3 episodes" in capsys.readouterr().out
    saved = json.loads(out.read_text())
    assert [b["success"] for b in saved["tables"]["policy"]["bins"]] == [1.0, 0.0]
    assert plot.stat().st_size > 1000
