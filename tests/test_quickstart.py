"""``graff quickstart``: the dry run lists every stage and writes nothing."""

from __future__ import annotations

import pytest

from graff.cli import main
from graff.quickstart import PRESETS, STAGES


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_dry_run_lists_every_stage_with_settings(preset, tmp_path, capsys):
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


def test_finished_stages_are_reported_as_skipped(tmp_path, capsys):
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
