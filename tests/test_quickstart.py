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
