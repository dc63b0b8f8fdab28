"""ObjectAsset: save/load round trip and clear errors on invalid content."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from graff.objects.asset import AssetError, ObjectAsset
from graff.objects.builtin import make_builtin


def _cube_asset(**overrides) -> ObjectAsset:
    cube = trimesh.creation.box([0.05, 0.05, 0.05])
    cube.apply_translation([0.0, 0.0, 0.025])
    fields = {"name": "cube", "category": "cube", "split": "novel", "visual": cube,
              "pieces": [cube.copy()]}  # fmt: skip
    return ObjectAsset(**{**fields, **overrides})


def _assert_same(a: ObjectAsset, b: ObjectAsset) -> None:
    for key in ("name", "category", "split", "source", "mass", "scale", "metadata"):
        assert getattr(a, key) == getattr(b, key), key
    np.testing.assert_array_equal(a.visual.vertices, b.visual.vertices)
    np.testing.assert_array_equal(a.visual.faces, b.visual.faces)
    assert len(a.pieces) == len(b.pieces)
    for pa, pb in zip(a.pieces, b.pieces, strict=True):
        np.testing.assert_array_equal(pa.vertices, pb.vertices)
        np.testing.assert_array_equal(pa.faces, pb.faces)
    for key in ("contact", "functional"):
        if getattr(a, key) is None:
            assert getattr(b, key) is None, key
        else:
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


def test_builtin_round_trip(tmp_path: Path) -> None:
    asset = make_builtin("mug", seed=1)
    loaded = ObjectAsset.load(asset.save(tmp_path / "mug"))
    _assert_same(asset, loaded)
    assert loaded.functional is not None and loaded.contact is not None


def test_vertices_round_trip_bit_exactly(tmp_path: Path) -> None:
    asset = make_builtin("mug", seed=1)
    _assert_same(asset, ObjectAsset.load(asset.save(tmp_path / "mug")))


def test_round_trip_without_contact_and_resave(tmp_path: Path) -> None:
    asset = _cube_asset(mass=0.3, scale=1.2, source="mesh", metadata={"file": "cube.stl"})
    folder = asset.save(tmp_path / "cube")
    _assert_same(asset, ObjectAsset.load(folder))
    with_contact = _cube_asset(contact=np.linspace(0, 1, len(asset.visual.vertices)))
    with_contact.save(folder)  # overwrite: contact added, then removed again
    _assert_same(with_contact, ObjectAsset.load(folder))
    asset.save(folder)
    assert not (folder / "contact.npy").exists()
    _assert_same(asset, ObjectAsset.load(folder))


def test_contact_outside_unit_interval() -> None:
    with pytest.raises(AssetError, match=r"'cube': contact values must lie in \[0, 1\]"):
        _cube_asset(contact=np.full(8, 1.5))
    with pytest.raises(AssetError, match=r"contact map has shape \(3,\), expected \(8,\)"):
        _cube_asset(contact=np.zeros(3))


def test_bad_contact_file_names_the_folder(tmp_path: Path) -> None:
    folder = _cube_asset(contact=np.zeros(8)).save(tmp_path / "cube")
    np.save(folder / "contact.npy", np.full(8, -0.5))
    with pytest.raises(AssetError, match=rf"{folder}: .*contact values must lie in \[0, 1\]"):
        ObjectAsset.load(folder)


def test_missing_folder_or_metadata(tmp_path: Path) -> None:
    with pytest.raises(AssetError, match=r"nowhere: no such object folder"):
        ObjectAsset.load(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(AssetError, match=r"object\.json: missing"):
        ObjectAsset.load(tmp_path / "empty")


def test_non_watertight_piece() -> None:
    open_box = trimesh.creation.box([0.05, 0.05, 0.05])
    open_box.update_faces(np.arange(2, len(open_box.faces)))
    with pytest.raises(AssetError, match="collision piece 0: collision piece is not watertight"):
        _cube_asset(pieces=[open_box])


def test_missing_piece_file(tmp_path: Path) -> None:
    folder = _cube_asset().save(tmp_path / "cube")
    (folder / "pieces" / "0.ply").unlink()
    with pytest.raises(AssetError, match=r"0\.ply: mesh file not found"):
        ObjectAsset.load(folder)
