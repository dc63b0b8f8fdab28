"""Learning curves from a run's episodes.csv and training.json."""

import json

import pytest

from graff.cli import main
from graff.policy.curve import episode_rows, training_curve

HEADER = "timesteps,env,object,success,held_steps,return,reward_success,final_affordance_distance"


def _run(tmp_path):
    rows = [
        "100,0,mug,False,0,-5,0.0,0.30",
        "150,1,mug,False,0,-4,6.0,0.10",
        "250,0,mug,True,50,40,60.0,0.02",
        "260,1,mug,False,0,-3,0.0,nan",
    ]
    (tmp_path / "episodes.csv").write_text("\n".join([HEADER, *rows]) + "\n")
    sessions = [{"command": "graff train --seed 3", "start_step": 0, "end_step": 300}]
    training = {"steps": 300, "seconds": 30.0, "checkpoints": {"128": 12.0, "256": 25.0},
                "sessions": sessions}  # fmt: skip
    (tmp_path / "training.json").write_text(json.dumps(training))
    (tmp_path / "config.json").write_text(json.dumps({"seed": 3}))
    return tmp_path


def test_curve_bins_episodes_by_env_steps(tmp_path):
    curve = training_curve(_run(tmp_path), bin_steps=200)
    first, second = curve["curve"]
    assert first["steps_up_to"] == 200 and first["episodes"] == 2 and first["success"] == 0
    assert first["mean_held_steps"] == 3.0 and first["episodes_holding_at_all"] == 0.5
    assert first["mean_final_affordance_distance_m"] == pytest.approx(0.2)
    assert second["success"] == 0.5 and second["mean_final_affordance_distance_m"] == 0.02
    assert curve["seed"] == 3 and curve["training_sessions"][0]["command"] == "graff train --seed 3"


def test_episodes_from_banked_start_states_stay_out_of_the_curve(tmp_path):
    header = HEADER + ",start_step"
    rows = ["100,0,mug,True,50,40,60.0,0.02,24", "150,1,mug,False,0,-4,0.0,0.10,-1"]
    (tmp_path / "episodes.csv").write_text("\n".join([header, *rows]) + "\n")
    (first,) = training_curve(tmp_path, bin_steps=200)["curve"]
    assert first["episodes"] == 1 and first["success"] == 0


def test_a_run_over_several_objects_gets_a_curve_per_object(tmp_path):
    rows = [
        "100,0,mug,False,0,-5,10.0,0.30",
        "120,1,apple,True,50,40,60.0,0.02",
        "140,0,apple,False,0,-4,0.0,0.10",
    ]
    (tmp_path / "episodes.csv").write_text("\n".join([HEADER, *rows]) + "\n")
    (entry,) = training_curve(tmp_path, bin_steps=200)["curve"]
    assert entry["mean_held_steps"] == pytest.approx(70 / 3)
    assert entry["per_object"]["mug"]["mean_held_steps"] == 10.0
    assert entry["per_object"]["apple"]["success"] == 0.5
    assert entry["per_object"]["apple"]["episodes"] == 2
    assert "per_object" not in training_curve(_run(tmp_path), bin_steps=200)["curve"][0]


def test_graff_curve_writes_json_with_its_command(tmp_path, capsys):
    (tmp_path / "run").mkdir()
    run = _run(tmp_path / "run")
    out = tmp_path / "curve.json"
    assert main(["curve", str(run), "--bin", "200", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert "command" in result and len(result["curve"]) == 2
    assert main(["curve", str(tmp_path / "nothing")]) == 2
    assert "no episodes.csv" in capsys.readouterr().err


def test_graff_curve_plots_several_runs_and_keeps_out_to_one(tmp_path, capsys):
    runs = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        runs.append(str(_run(tmp_path / name)))
    plot = tmp_path / "curves.png"
    assert main(["curve", *runs, "--bin", "200", "--plot", str(plot)]) == 0
    assert plot.stat().st_size > 1000
    assert main(["curve", *runs, "--out", str(tmp_path / "c.json")]) == 2
    assert "--out takes one RUN" in capsys.readouterr().err


def test_episodes_a_resumed_run_did_again_are_counted_once(tmp_path):
    rows = [
        "100,0,mug,False,0,-5,0.0,0.3",
        "200,0,mug,False,0,-5,0.0,0.3",
        "300,0,mug,False,0,-5,0.0,0.3",  # logged after the checkpoint at 200, then killed
        "250,0,mug,False,0,-5,0.0,0.3",  # the resumed session from 200 on
        "300,1,mug,False,0,-5,0.0,0.3",
    ]
    path = tmp_path / "episodes.csv"
    path.write_text("\n".join([HEADER, *rows]) + "\n")
    kept = episode_rows(path)
    assert [(r["timesteps"], r["env"]) for r in kept] == [
        ("100", "0"),
        ("200", "0"),
        ("250", "0"),
        ("300", "1"),
    ]
    assert [r["timesteps"] for r in episode_rows(path, upto=200)] == ["100", "200"]
