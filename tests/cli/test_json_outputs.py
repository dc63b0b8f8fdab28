"""``--json`` outputs keep their shape: scripts that read them must not break silently."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from graff.cli import main
from graff.objects.asset import ObjectAsset

ROW = [
    "episodes", "success", "stability", "functionality", "functional_grasps",
    "final_affordance_distance", "unstable", "mean_held_steps", "holding_at_all",
    "contact_on_affordance", "contact_functionality", "affordance_point_error",
    "affordance_region_miss",
]  # fmt: skip
"""The metrics of a per-object row and of the mean, in their order."""
CONFIG = [
    "episodes", "seed", "hold_steps", "force", "perturb_steps", "functional_threshold",
    "stability", "stability_protocol",
]  # fmt: skip


def _shape(value: object) -> object:
    """Keys in order, nested; leaves reduced to their type's name."""
    if isinstance(value, dict):
        return {key: _shape(item) for key, item in value.items()}
    return type(value).__name__


@pytest.fixture(scope="module")
def block_folder(block: ObjectAsset, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return block.save(tmp_path_factory.mktemp("objects") / "block")


@pytest.mark.parametrize("command", [["expert", "run"], ["evaluate", "expert"]])
def test_the_protocols_json_keeps_its_keys(command, block_folder, capsys):
    args = ["--objects", str(block_folder), "--episodes", "1", "--json", "--no-progress"]
    assert main([*command, *args]) == 0
    result = json.loads(capsys.readouterr().out)
    extras = ["expert"] if command[0] == "expert" else []
    assert list(result) == [
        "policy", *extras, "per_object", "mean", "failures", "config", "env_options"
    ]  # fmt: skip
    assert result["failures"] == {"block": {}}  # the block is held: no failure to count
    assert list(result["config"]) == CONFIG
    assert list(result["per_object"]) == ["block"]
    assert list(result["per_object"]["block"]) == ROW and list(result["mean"]) == ROW
    assert set(_shape(result["mean"]).values()) <= {"float", "int", "NoneType"}
