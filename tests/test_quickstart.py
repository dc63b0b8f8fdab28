"""``graff quickstart``: the dry run lists every stage and writes nothing; the Stage I
precision is resolved once; estimates come from unit costs calibrated on the machine."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from graff import quickstart
from graff.affordance import train as training
from graff.affordance.config import ModelConfig, TrainConfig
from graff.cli import main
from graff.quickstart import (
    COSTS,
    PRESETS,
    REFERENCE_COSTS,
    STAGES,
    Stage,
    _minutes,
    calibrate,
    estimates,
    timing_table,
)

TINY_FPN = TrainConfig(
    model=ModelConfig(encoder="resnet18", image_size=64, pyramid_channels=16,
                      segmentation_channels=32),
    batch_size=2, threads=1, precision="fp32",
)  # fmt: skip


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_dry_run_lists_every_stage_with_settings(preset, fake_calibration, tmp_path, capsys):
    out = tmp_path / "qs"
    assert main(["quickstart", "--preset", preset, "--dry-run", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for index, stage in enumerate(STAGES, start=1):
        assert f"[{index}/{len(STAGES)}] {stage.name}: {stage.description}" in printed
        assert f"    {stage.name}: " in printed
    assert not any(out.rglob("*.json")), "a dry run must not start or mark any stage"


def test_stages_cover_the_pipeline():
    names = [stage.name for stage in STAGES]
    assert names == [
        "affordance-data",
        "affordance-train",
        "affordance-eval",
        "policies",
        "evaluate",
        "shipped",
        "report",
    ]


def test_finished_stages_are_reported_as_skipped(fake_calibration, tmp_path, capsys):
    out = tmp_path / "qs"
    (out / "stages").mkdir(parents=True)
    (out / "stages" / "affordance-data.json").write_text("{}")
    main(["quickstart", "--dry-run", "--out", str(out)])
    assert "affordance-data: render (image, affordance mask) pairs (done, skipped)" in (
        capsys.readouterr().out
    )


def test_shipped_policies_are_evaluated_with_a_video(tmp_path):
    from dataclasses import replace

    from graff.io import write_json
    from graff.policy.config import TrainConfig
    from graff.policy.export import export_policy
    from graff.policy.train import train
    from graff.quickstart import _shipped, _shipped_section

    config = TrainConfig.from_preset("smoke", objects=("mug",), ppo_n_envs=1, ppo_total_steps=64)
    run = train(config, tmp_path / "run", progress=False).parent
    export_policy(run, tmp_path / "policies" / "smoke-mug")
    out = tmp_path / "qs"
    quick = replace(PRESETS["cpu"], shipped_policies=str(tmp_path / "policies"), shipped_episodes=1)
    outputs = _shipped(quick, out)
    row = outputs["policies"]["smoke-mug"]
    assert row["per_object"]["mug"]["episodes"] == 1
    assert (out / "report" / "shipped-smoke-mug.gif").stat().st_size > 0
    write_json(out / "stages" / "shipped.json", {"outputs": outputs})
    section = "\n".join(_shipped_section(out))
    assert "| smoke-mug | mug | 1 |" in section and "shipped-smoke-mug.gif" in section


def test_no_shipped_policies_is_said_plainly(tmp_path):
    from graff.quickstart import _shipped_section, shipped_policies

    assert shipped_policies(tmp_path / "nothing") == []
    assert "No shipped policies were found" in "\n".join(_shipped_section(tmp_path))


# ------------------------------------------------------- precision, calibration, estimates
FAKE_COSTS = {name: 0.5 for name in COSTS}


@pytest.fixture
def fake_calibration(monkeypatch):
    """Calibration that measures nothing: every unit cost 0.5 s."""
    monkeypatch.setattr(quickstart, "calibrate", lambda config: dict(FAKE_COSTS))


@pytest.mark.parametrize(("native", "expected"), [(True, "bf16"), (False, "fp32")])
def test_auto_precision_is_resolved_once_and_shown(
    monkeypatch, fake_calibration, tmp_path, capsys, native, expected
):
    monkeypatch.setattr(training, "native_bf16", lambda: native)
    main(["quickstart", "--dry-run", "--out", str(tmp_path / "qs")])
    printed = capsys.readouterr().out
    assert printed.count("Stage I precision:") == 1
    assert f"Stage I precision: {expected} (auto" in printed
    assert f"'precision': '{expected}'" in printed  # the affordance-train settings


def test_an_explicit_precision_is_kept(monkeypatch, fake_calibration, tmp_path, capsys):
    monkeypatch.setattr(training, "native_bf16", lambda: True)
    main(["quickstart", "--dry-run", "--precision", "fp32", "--out", str(tmp_path / "qs")])
    assert "Stage I precision: fp32\n" in capsys.readouterr().out


def test_a_dry_run_without_calibration_uses_the_reference_costs(tmp_path, capsys, monkeypatch):
    def fail(config):
        raise AssertionError("--no-calibrate must not calibrate")

    monkeypatch.setattr(quickstart, "calibrate", fail)
    main(["quickstart", "--dry-run", "--no-calibrate", "--out", str(tmp_path / "qs")])
    printed = capsys.readouterr().out
    assert "estimates from reference costs" in printed
    config = quickstart.resolve(PRESETS["cpu"])
    train_s = _minutes(estimates(config, REFERENCE_COSTS)["affordance-train"])
    assert f"affordance-train: train the FPN affordance model (Dice loss) (about {train_s})" in (
        printed
    )


@pytest.fixture
def tiny_fpn(monkeypatch):
    """Stage I timing on a tiny FPN (the presets' 256-pixel one is slow for a test)."""
    time_steps = training.time_steps
    monkeypatch.setattr(
        training, "time_steps", lambda config, steps, warmup: time_steps(TINY_FPN, steps, warmup)
    )


@pytest.mark.slow
def test_calibration_measures_every_unit_cost(monkeypatch, tiny_fpn):
    # The two measurements that start worker processes are faked; the rest run for real.
    rendering = {"worker": 1.0, "instance": 1.0, "image": 0.1}
    ppo = {"ppo_start": 1.0, "ppo_step": 0.01, "policy_load": 0.1}
    monkeypatch.setattr(quickstart, "_time_rendering", lambda config, scratch: rendering)
    monkeypatch.setattr(quickstart, "_time_ppo", lambda config, scratch: ppo)
    config = replace(PRESETS["cpu"], policy_objects=("mug",), affordance_precision="fp32")
    costs = calibrate(config)
    assert set(costs) == set(COSTS)
    assert all(value > 0 for value in costs.values()), costs
    assert costs["ppo_step"] == 0.01  # what the measurements returned, unchanged


@pytest.mark.slow
def test_calibration_of_every_stage_on_this_machine(tiny_fpn):
    config = replace(PRESETS["cpu"], policy_preset="smoke", policy_objects=("mug",),
                     affordance_precision="fp32")  # fmt: skip
    costs = calibrate(config)
    assert set(costs) == set(COSTS)
    assert all(value > 0 for value in costs.values()), costs


def test_estimates_are_made_of_the_unit_costs():
    config = replace(PRESETS["cpu"], affordance_precision="fp32")
    base = estimates(config, FAKE_COSTS)
    assert set(base) == {stage.name for stage in STAGES}
    assert all(value > 0 for value in base.values()), base
    doubled = estimates(config, {name: 2 * value for name, value in FAKE_COSTS.items()})
    assert doubled == pytest.approx({name: 2 * value for name, value in base.items()})
    slower = estimates(config, {**FAKE_COSTS, "fpn_train": 1.5})
    seen = quickstart._render_counts(config)["seen"]
    epochs = config.affordance_epochs
    assert slower["affordance-train"] - base["affordance-train"] == pytest.approx(
        epochs * seen["train"] * 1.0
    )
    assert {k: v for k, v in slower.items() if k != "affordance-train"} == {
        k: v for k, v in base.items() if k != "affordance-train"
    }


def test_stage_markers_carry_the_estimate_beside_the_seconds(
    monkeypatch, fake_calibration, tmp_path
):
    stages = (
        Stage("one", "first", lambda c, out: {"n": 1}, estimate_s=lambda c, k: 10 * k["image"]),
        Stage("two", "second", lambda c, out: {}, estimate_s=lambda c, k: 200 * k["episode"]),
    )
    out = tmp_path / "qs"
    config = replace(PRESETS["cpu"], affordance_precision="fp32")
    quickstart.run(config, out, stages=stages)
    marker = json.loads((out / "stages" / "one.json").read_text())
    assert marker["estimate_s"] == 5.0 and marker["seconds"] >= 0
    assert marker["costs"] == {"source": "measured", **FAKE_COSTS}
    assert marker["outputs"] == {"n": 1}
    calibration = json.loads((out / "calibration.json").read_text())
    assert calibration["costs"] == FAKE_COSTS and calibration["precision"] == "fp32"
    assert calibration["estimates"] == {"one": 5.0, "two": 100.0}
    table = timing_table(out, stages)
    assert table[:2] == ["| stage | estimate | took |", "|---|---|---|"]
    assert table[2].startswith("| calibration | — | ")
    assert table[3] == "| one | 5 s | 0 s |" and table[4].startswith("| two | 1.7 min | ")
    (out / "stages" / "two.json").unlink()  # a stage not finished: its estimate alone
    assert timing_table(out, stages)[-1] == "| two | 1.7 min | — |"
