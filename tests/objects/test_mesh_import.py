"""Mesh import: size, rest pose, CoACD pieces and their cache, clear errors on bad files."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from graff.objects import mesh_import
from graff.objects.asset import AssetError, is_convex_piece
from graff.objects.mesh_import import import_mesh


def _l_shape() -> trimesh.Trimesh:
    """A watertight L: a 10 cm bar with a 10 cm upright at one end (non-convex)."""
    bar = trimesh.creation.box([0.10, 0.03, 0.03])
    upright = trimesh.creation.box([0.03, 0.03, 0.10])
    upright.apply_translation([0.035, 0.0, 0.065])
    return trimesh.boolean.union([bar, upright])


@pytest.fixture
def cache(tmp_path: Path) -> Path:
    return tmp_path / "cache"


def _assert_rest_pose(asset, size: float) -> None:
    assert np.max(asset.extents) == pytest.approx(size, rel=1e-6)
    pieces = np.vstack([p.vertices for p in asset.pieces])
    assert pieces[:, 2].min() == pytest.approx(0.0, abs=1e-6)
    assert asset.visual.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-6)
    lo, hi = pieces.min(axis=0), pieces.max(axis=0)
    np.testing.assert_allclose((lo + hi)[:2] / 2, 0.0, atol=1e-6)


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".glb"])
def test_import_l_shape(tmp_path: Path, cache: Path, suffix: str) -> None:
    path = tmp_path / f"ell{suffix}"
    _l_shape().export(path)
    asset = import_mesh(path, cache_dir=cache)
    assert (asset.name, asset.category) == ("ell", "ell")
    assert (asset.split, asset.source) == ("novel", "mesh")
    assert asset.contact is None and not asset.affordance_mask.any()
    _assert_rest_pose(asset, 0.15)
    assert len(asset.pieces) >= 2
    assert all(is_convex_piece(p) and p.is_watertight for p in asset.pieces)
    # the pieces cover the solid: together about as large as the L itself (+ hull slack)
    volume = sum(p.volume for p in asset.pieces)
    assert asset.visual.volume <= volume < 1.3 * asset.visual.volume


def test_torus_size_and_stable_pose(tmp_path: Path, cache: Path) -> None:
    torus = trimesh.creation.torus(major_radius=0.05, minor_radius=0.015)
    torus.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    path = tmp_path / "ring.obj"
    torus.export(path)
    asset = import_mesh(path, name="ring", size=0.2, cache_dir=cache)
    assert asset.name == "ring"
    _assert_rest_pose(asset, 0.2)
    # standing on its rim in the file; a torus rests flat
    assert asset.extents[2] == pytest.approx(0.2 * 0.3 / 1.3, rel=1e-3)
    assert len(asset.pieces) >= 4


def test_keep_pose(tmp_path: Path, cache: Path) -> None:
    path = tmp_path / "post.stl"
    trimesh.creation.box([0.02, 0.03, 0.10]).export(path)
    upright = import_mesh(path, cache_dir=cache, stable_pose=False)
    assert upright.extents[2] == pytest.approx(0.15)
    flat = import_mesh(path, cache_dir=cache)
    assert flat.extents[2] == pytest.approx(0.03)


def test_decomposition_is_cached(tmp_path: Path, cache: Path, monkeypatch) -> None:
    path = tmp_path / "ell.obj"
    _l_shape().export(path)
    calls = []
    run_coacd = mesh_import.coacd.run_coacd

    def counting(*args, **kwargs):
        calls.append(kwargs["threshold"])
        return run_coacd(*args, **kwargs)

    monkeypatch.setattr(mesh_import.coacd, "run_coacd", counting)
    first = import_mesh(path, cache_dir=cache)
    second = import_mesh(path, cache_dir=cache)
    assert calls == [mesh_import.COACD_THRESHOLD]
    assert len(list(cache.glob("*.npz"))) == 1
    assert second.metadata["coacd_key"] == first.metadata["coacd_key"]
    for a, b in zip(first.pieces, second.pieces, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)
    import_mesh(path, cache_dir=cache, threshold=0.2)  # other settings: recomputed
    assert calls == [mesh_import.COACD_THRESHOLD, 0.2]


def test_cache_dir_from_environment(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("GRAFF_CACHE", str(tmp_path / "graff"))
    assert mesh_import.default_cache_dir() == tmp_path / "graff" / "coacd"


def test_undecomposable_open_mesh_is_reported(tmp_path: Path, cache: Path, monkeypatch) -> None:
    open_box = trimesh.creation.box([0.1, 0.05, 0.03])
    open_box.update_faces(np.arange(2, len(open_box.faces)))
    path = tmp_path / "tray.ply"
    open_box.export(path)
    sliver = (np.eye(3), np.array([[0, 1, 2]]))  # a flat "piece": dropped
    monkeypatch.setattr(mesh_import.coacd, "run_coacd", lambda *args, **kwargs: [sliver])
    with pytest.raises(AssetError, match=r"tray\.ply: .*no solid pieces.*not watertight"):
        import_mesh(path, cache_dir=cache)


# ------------------------------------------------------------------- bad input
def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(AssetError, match=r"nothing\.obj: mesh file not found"):
        import_mesh(tmp_path / "nothing.obj")


def test_unsupported_format(tmp_path: Path) -> None:
    path = tmp_path / "notes.txt"
    path.write_text("hello")
    with pytest.raises(AssetError, match=r"notes\.txt: unsupported mesh format"):
        import_mesh(path)


def test_mesh_without_faces(tmp_path: Path) -> None:
    path = tmp_path / "points.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n")
    with pytest.raises(AssetError, match=r"points\.obj: mesh has no faces"):
        import_mesh(path)


def test_flat_mesh(tmp_path: Path) -> None:
    sheet = trimesh.creation.box([0.1, 0.1, 0.01])
    sheet.vertices[:, 2] = 0.0
    sheet.apply_transform(trimesh.transformations.rotation_matrix(0.6, [1, 1, 0]))  # tilted
    path = tmp_path / "sheet.stl"
    sheet.export(path)
    with pytest.raises(AssetError, match=r"sheet\.stl: mesh is degenerate \(flat"):
        import_mesh(path)


def test_non_finite_vertices(tmp_path: Path) -> None:
    path = tmp_path / "broken.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 nan\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    with pytest.raises(AssetError, match=r"broken\.obj: mesh has non-finite"):
        import_mesh(path)


def test_default_cache_dir_is_inside_the_environment(monkeypatch) -> None:
    monkeypatch.delenv("GRAFF_CACHE", raising=False)
    cache = mesh_import.default_cache_dir()
    assert cache.is_relative_to(Path(sys.prefix))
    assert not cache.is_relative_to(Path.home() / ".cache")
