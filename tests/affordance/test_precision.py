"""Stage I precision ``auto``: bfloat16 only where the CPU runs it natively, float32 elsewhere."""

from __future__ import annotations

import json
import logging
from dataclasses import replace

import pytest

from graff.affordance import train as training
from graff.affordance.config import PRESETS, TrainConfig
from graff.affordance.train import describe_precision, resolve_precision, train, train_step

from .conftest import TINY_TRAIN


@pytest.mark.parametrize(("native", "expected"), [(True, "bf16"), (False, "fp32")])
def test_auto_resolves_by_the_cpu(monkeypatch, native, expected):
    monkeypatch.setattr(training, "native_bf16", lambda: native)
    assert resolve_precision("auto") == expected
    assert resolve_precision("fp32") == "fp32" and resolve_precision("bf16") == "bf16"
    assert describe_precision("auto", expected).startswith(f"Stage I precision: {expected} (auto")


def test_presets_choose_automatically():
    assert PRESETS["cpu"].precision == "auto" and PRESETS["paper"].precision == "auto"


@pytest.mark.parametrize(("native", "expected"), [(True, "bf16"), (False, "fp32")])
def test_a_run_records_the_resolved_precision(
    tiny_data, tmp_path, monkeypatch, caplog, native, expected
):
    monkeypatch.setattr(training, "native_bf16", lambda: native)
    auto = replace(TINY_TRAIN, precision="auto", epochs=1)
    with caplog.at_level(logging.INFO, logger="graff.affordance.train"):
        summary = train(tiny_data, tmp_path / "run", auto, progress=False)
    assert summary["precision"] == expected
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["train"]
    assert saved["precision"] == expected
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["precision"] == expected
    assert f"Stage I precision: {expected} (auto" in caplog.text


def test_a_resumed_run_keeps_the_precision_it_started_with(tiny_data, tmp_path, monkeypatch):
    auto = replace(TINY_TRAIN, precision="auto", epochs=1)
    monkeypatch.setattr(training, "native_bf16", lambda: False)
    train(tiny_data, tmp_path / "run", auto, progress=False)
    monkeypatch.setattr(training, "native_bf16", lambda: True)  # as if on another machine
    summary = train(tiny_data, tmp_path / "run", replace(auto, epochs=2), resume=True,
                    progress=False)  # fmt: skip
    assert summary["precision"] == "fp32" and summary["epochs"] == 2


def test_train_step_needs_a_resolved_precision():
    with pytest.raises(ValueError, match="resolved precision"):
        train_step(None, None, None, None, TrainConfig())  # type: ignore[arg-type]
