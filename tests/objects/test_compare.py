"""The built-in library against the paper's objects (``graff objects compare``)."""

import json

import pytest

from graff.cli import main
from graff.objects.builtin import PAPER_EXTENTS_CM


@pytest.mark.slow
def test_compare_reports_sizes_and_coverage_without_contactdb(tmp_path, capsys) -> None:
    out = tmp_path / "compare.json"
    assert (
        main(["objects", "compare", "--contactdb", str(tmp_path / "none"), "--out", str(out)]) == 0
    )
    rows = json.loads(out.read_text())["per_category"]
    assert rows["mug"]["paper_extents_cm"] == list(PAPER_EXTENTS_CM["mug"])
    assert rows["pencil"]["paper_extents_cm"] is None
    assert all(row["contactdb_coverage"] is None for row in rows.values())
    assert all(0.0 < row["coverage"] < 1.0 for row in rows.values())
    assert "toothbrush" in capsys.readouterr().out
