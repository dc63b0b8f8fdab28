"""``graff objects``: list, show, export, import, run in-process through ``graff.cli.main``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

import graff.cli
from graff.objects.asset import AssetError, ObjectAsset
from graff.objects.builtin import builtin_names, make_builtin

ROW_KEYS = {"name", "category", "split", "source", "pieces", "affordance_points"}


@pytest.fixture
def graff_main(monkeypatch, capsys):
    """Run ``graff ARGS`` with only the objects commands wired in; returns (rc, out, err)."""
    assert "graff.cli.objects" in graff.cli.STAGE_CLIS
    monkeypatch.setattr(graff.cli, "STAGE_CLIS", ("graff.cli.objects",))

    def run(*argv: str) -> tuple[int, str, str]:
        rc = graff.cli.main(list(argv))
        out, err = capsys.readouterr()
        return rc, out, err

    return run


def test_list_json_and_table(graff_main, tmp_path: Path) -> None:
    rc, out, _ = graff_main("objects", "list", "--json", "--contactdb", str(tmp_path))
    assert rc == 0
    rows = json.loads(out)
    assert [row["name"] for row in rows] == builtin_names()
    for row in rows:
        assert set(row) >= ROW_KEYS
        assert row["split"] in ("seen", "novel") and row["affordance_points"] > 0
    rc, out, _ = graff_main("objects", "list", "--contactdb", str(tmp_path))
    lines = out.splitlines()
    assert rc == 0 and len(lines) == 1 + len(rows)
    assert lines[0].split() == ["name", "category", "split", "source", "pieces", "affordance",
                                "points"]  # fmt: skip
    assert lines[1].split()[0] == rows[0]["name"]


def test_export_round_trip(graff_main, tmp_path: Path) -> None:
    rc, out, _ = graff_main("objects", "export", "mug-2", str(tmp_path / "mug"))
    assert rc == 0 and out.strip() == str(tmp_path / "mug")
    loaded = ObjectAsset.load(tmp_path / "mug")
    expected = make_builtin("mug", seed=2)
    assert loaded.name == "mug-2" and loaded.summary() == expected.summary()
    np.testing.assert_array_equal(loaded.contact, expected.contact)


def test_export_a_variant_stood_on_its_end(graff_main, tmp_path: Path, block: ObjectAsset) -> None:
    folder = block.save(tmp_path / "block")
    rc, _, err = graff_main(
        "objects", "export", str(folder), str(tmp_path / "tipped"), "--rename", "tipped",
        "--tilt", "90", "--scale", "1.5",
    )  # fmt: skip
    assert rc == 0 and "warning" not in err
    tipped = ObjectAsset.load(tmp_path / "tipped")
    assert (tipped.name, tipped.scale, tipped.category) == ("tipped", 1.5, block.category)
    # the 10 cm tall body now lies along y, resting on the table, contact map unchanged
    np.testing.assert_allclose(tipped.extents, block.extents[[0, 2, 1]], atol=1e-6)
    assert tipped.visual.bounds[0, 2] == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_array_equal(tipped.contact, block.contact)
    assert tipped.metadata["variant_of"] == "block"
    rc, _, err = graff_main("objects", "export", str(folder), str(tmp_path / "x"), "--tilt", "90")
    assert rc != 0 and "--rename" in err and len(err.strip().splitlines()) == 1


def test_export_a_variant_tipped_about_y(graff_main, tmp_path: Path, block: ObjectAsset) -> None:
    folder = block.save(tmp_path / "block")
    rc, _, _ = graff_main(
        "objects", "export", str(folder), str(tmp_path / "up"), "--rename", "up",
        "--tilt", "90", "--tilt-axis", "y",
    )  # fmt: skip
    assert rc == 0
    tipped = ObjectAsset.load(tmp_path / "up")
    # about y, the x extent and the height trade places
    np.testing.assert_allclose(tipped.extents, block.extents[[2, 1, 0]], atol=1e-6)
    assert tipped.metadata["tilt_axis"] == "y"
    with pytest.raises(AssetError, match="tilt axis must be one of x, y"):
        block.variant("bad", tilt_deg=90, tilt_axis="z")


def test_a_variant_that_does_not_rest_as_posed_is_reported(
    graff_main, tmp_path: Path, block: ObjectAsset
) -> None:
    folder = block.save(tmp_path / "block")
    rc, out, err = graff_main(
        "objects", "export", str(folder), str(tmp_path / "edge"), "--rename", "edge",
        "--tilt", "45",
    )  # fmt: skip
    assert rc == 0 and out.strip() == str(tmp_path / "edge")  # written anyway
    assert err.startswith("warning: edge does not rest as posed") and "tips" in err


def test_show_writes_png(graff_main, tmp_path: Path, block: ObjectAsset) -> None:
    folder = block.save(tmp_path / "block")
    rc, _, _ = graff_main("objects", "show", str(folder), "--out", str(tmp_path / "block.png"))
    assert rc == 0
    assert (tmp_path / "block.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_import_mesh(graff_main, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("GRAFF_CACHE", str(tmp_path / "cache"))
    path = tmp_path / "brick.stl"
    trimesh.creation.box([0.2, 0.1, 0.05]).export(path)
    out_dir = tmp_path / "brick"
    rc, _, _ = graff_main("objects", "import", str(path), "--name", "brick", "--out", str(out_dir))
    assert rc == 0
    asset = ObjectAsset.load(out_dir)
    assert (asset.name, asset.split, asset.source) == ("brick", "novel", "mesh")
    assert max(asset.extents) == pytest.approx(0.15, rel=1e-6)
    assert list((tmp_path / "cache" / "coacd").glob("*.npz"))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("objects", "export", "nope", "x"), "unknown object 'nope': expected a built-in name"),
        (
            ("objects", "show", "contactdb:nope", "--out", "x.png", "--contactdb", "{tmp}"),
            "no such ContactDB object",
        ),
    ],
)
def test_unknown_object_is_one_line_exit_2(graff_main, tmp_path: Path, argv, message) -> None:
    rc, out, err = graff_main(*(arg.format(tmp=tmp_path) for arg in argv))
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("graff objects: error: ")
    assert message in err


@pytest.mark.usefixtures("graff_main")
def test_help_lists_actions(capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        graff.cli.main(["objects", "--help"])
    assert exit_info.value.code == 0
    help_text = capsys.readouterr().out
    for action in ("list", "show", "export", "import"):
        assert action in help_text
