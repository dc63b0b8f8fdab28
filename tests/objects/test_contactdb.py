"""ContactDB loader: the twelve real objects (skipped without the data) and error handling."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from trimesh.transformations import euler_matrix, rotation_matrix

from graff.objects.asset import AssetError, is_convex_piece
from graff.objects.builtin import COVERAGE_TOLERANCE, make_builtin
from graff.objects.contactdb import (
    CONTACT_FULL_RADIUS,
    CONTACT_ZERO_RADIUS,
    MUJOCO_EULER_AXES,
    contactdb_names,
    default_contactdb_root,
    load_contact_points,
    load_contactdb,
)
from graff.sim.entities import add_object, add_table

ROOT = default_contactdb_root()
HAVE_DATA = ROOT is not None and ROOT.is_dir()
needs_data = pytest.mark.skipif(not HAVE_DATA, reason="ContactDB data not found")
NAMES = contactdb_names(ROOT) if HAVE_DATA else []
EXPECTED = {
    "apple", "cell_phone", "cup", "door_knob", "hammer", "knife", "light_bulb", "mouse",
    "pan", "stapler", "toothbrush", "toothpaste",
}  # fmt: skip
WITHOUT_SCAN = {"knife", "pan", "toothbrush"}


@pytest.fixture(scope="module")
def assets() -> dict:
    return {name: load_contactdb(name, ROOT) for name in NAMES}


# -------------------------------------------------------------------- real data
@needs_data
def test_all_twelve_objects_found() -> None:
    assert set(NAMES) == EXPECTED


@needs_data
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_loads_in_rest_pose_with_affordance(assets: dict, name: str) -> None:
    asset = assets[name]
    assert (asset.name, asset.category, asset.split, asset.source) == (
        f"contactdb:{name}", name, "seen", "contactdb",
    )  # fmt: skip
    assert asset.mass == 1.0
    pieces = np.vstack([p.vertices for p in asset.pieces])
    assert pieces[:, 2].min() == pytest.approx(0.0, abs=1e-6)
    lo, hi = pieces.min(axis=0), pieces.max(axis=0)
    np.testing.assert_allclose((lo + hi)[:2] / 2, 0.0, atol=1e-6)
    assert all(p.is_watertight and is_convex_piece(p) for p in asset.pieces)
    # the scan sits on the pieces: within 3 mm of the collision geometry's box
    assert np.all(asset.visual.vertices >= lo - 0.003)
    assert np.all(asset.visual.vertices <= hi + 0.003)
    assert asset.has_contact_map and asset.affordance_mask.any()
    expected_source = "contact_points" if name in WITHOUT_SCAN else "scan"
    assert asset.metadata["contact_source"] == expected_source


@needs_data
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_compiles_and_rests_in_mujoco(assets: dict, name: str) -> None:
    spec = mujoco.MjSpec()
    add_table(spec)
    add_object(spec, assets[name], mass=1.0, scale=1.0)
    model = spec.compile()
    assert model.nbody == 3
    assert model.body_mass[2] == pytest.approx(1.0)
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=250)  # 0.5 s: a resting pose neither tips nor rolls
    assert np.linalg.norm(data.qpos[:3]) < 0.001
    tilt = 2 * np.degrees(np.arccos(min(1.0, abs(data.qpos[3]))))
    assert tilt < 2.0


@needs_data
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_contact_points_lie_on_the_pieces(assets: dict, name: str) -> None:
    points = load_contact_points(name, ROOT)
    rng = np.random.default_rng(0)
    sample = points[rng.choice(len(points), size=min(200, len(points)), replace=False)]
    distance = np.min(
        [trimesh.proximity.closest_point(piece, sample)[1] for piece in assets[name].pieces],
        axis=0,
    )
    assert distance.max() < 0.002


@needs_data
@pytest.mark.parametrize("name", sorted(WITHOUT_SCAN))
def test_contact_derived_from_contact_points(assets: dict, name: str) -> None:
    asset = assets[name]
    distance, _ = cKDTree(load_contact_points(name, ROOT)).query(asset.visual.vertices)
    assert np.all(asset.contact[distance <= CONTACT_FULL_RADIUS] == 1.0)
    assert np.all(asset.contact[distance >= CONTACT_ZERO_RADIUS + 1e-6] == 0.0)


# ------------------------------------------------------------------ conventions
def test_euler_matches_mujoco_xyz_in_radians() -> None:
    """A piece's ``euler`` is MuJoCo's default eulerseq 'xyz' (intrinsic: R = Rx Ry Rz)."""
    euler = [0.3, -0.7, 1.1]
    spec = mujoco.MjSpec()
    assert "".join(spec.compiler.eulerseq) == "xyz"
    spec.compiler.degree = False
    body = spec.worldbody.add_body(name="b")
    body.alt.type = mujoco.mjtOrientation.mjORIENTATION_EULER
    body.alt.euler = euler
    body.add_geom(size=[0.01, 0, 0])
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    ours = euler_matrix(*euler, axes=MUJOCO_EULER_AXES)[:3, :3]
    np.testing.assert_allclose(data.xmat[1].reshape(3, 3), ours, atol=1e-12)
    rx, ry, rz = (rotation_matrix(euler[k], np.eye(3)[k])[:3, :3] for k in range(3))
    np.testing.assert_allclose(ours, rx @ ry @ rz, atol=1e-12)


# ----------------------------------------------------------------------- errors
PLY_HEADER = """ply
format ascii 1.0
element vertex {n}
property float x
property float y
property float z
{colour}element face {m}
property list uchar int vertex_indices
end_header
"""


def _fake_object(root: Path, name: str = "block", grey: float | None = 0.6) -> Path:
    """A one-piece ContactDB object: a 4 cm cube, with a float-coloured scan if ``grey``."""
    folder = root / name
    (folder / "pieces").mkdir(parents=True)
    cube = trimesh.creation.box([0.04, 0.04, 0.04])
    cube.export(folder / "pieces" / "0.stl")
    meta = {
        "name": name,
        "scale": 1.0,
        "pieces": [{"file": "pieces/0.stl", "euler": [0.0, 0.0, 0.0]}],
        "contact_points": cube.vertices[:2].tolist(),
        "contact_map": None if grey is None else "contact_map.ply",
    }
    (folder / "object.json").write_text(json.dumps(meta))
    if grey is not None:
        colour = "".join(f"property float {c}\n" for c in ("red", "green", "blue"))
        lines = [PLY_HEADER.format(n=len(cube.vertices), m=len(cube.faces), colour=colour)]
        lines += [f"{x} {y} {z} {grey} {grey} {grey}\n" for x, y, z in cube.vertices]
        lines += [f"3 {a} {b} {c}\n" for a, b, c in cube.faces]
        (folder / "contact_map.ply").write_text("".join(lines))
    return folder


def test_fake_object_loads(tmp_path: Path) -> None:
    _fake_object(tmp_path)
    asset = load_contactdb("block", tmp_path)
    np.testing.assert_allclose(asset.contact, 0.6, atol=1e-6)
    assert asset.visual.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-6)
    assert contactdb_names(tmp_path) == ["block"]


def test_contact_from_points_without_scan(tmp_path: Path) -> None:
    _fake_object(tmp_path, grey=None)
    asset = load_contactdb("block", tmp_path)
    points = load_contact_points("block", tmp_path)
    assert points[:, 2].min() == pytest.approx(0.0)
    distance, _ = cKDTree(points).query(asset.visual.vertices)
    assert np.all(asset.contact[distance <= CONTACT_FULL_RADIUS] == 1.0)
    assert np.all(asset.contact[distance >= CONTACT_ZERO_RADIUS + 1e-6] == 0.0)
    assert 0 < asset.affordance_mask.sum() < len(asset.contact)


def test_missing_root_and_object(tmp_path: Path) -> None:
    with pytest.raises(AssetError, match="no such ContactDB folder"):
        load_contactdb("block", tmp_path / "nowhere")
    _fake_object(tmp_path)
    with pytest.raises(AssetError, match=r"nope: no such ContactDB object \(available: block\)"):
        load_contactdb("nope", tmp_path)


def test_missing_object_json(tmp_path: Path) -> None:
    (_fake_object(tmp_path) / "object.json").unlink()
    with pytest.raises(AssetError, match=r"object\.json: missing"):
        load_contactdb("block", tmp_path)


def test_missing_piece_file(tmp_path: Path) -> None:
    (_fake_object(tmp_path) / "pieces" / "0.stl").unlink()
    with pytest.raises(AssetError, match=r"0\.stl: mesh file not found"):
        load_contactdb("block", tmp_path)


def test_contact_outside_unit_interval(tmp_path: Path) -> None:
    _fake_object(tmp_path, grey=2.0)
    with pytest.raises(AssetError, match=r"contact_map\.ply: contact values must lie in \[0, 1\]"):
        load_contactdb("block", tmp_path)


def test_scan_without_colour(tmp_path: Path) -> None:
    folder = _fake_object(tmp_path)
    trimesh.creation.box([0.04, 0.04, 0.04]).export(folder / "contact_map.ply")
    with pytest.raises(AssetError, match="has no per-vertex colour"):
        load_contactdb("block", tmp_path)


@needs_data
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_builtin_counterpart_matches_its_size_and_contact_coverage(assets, name: str) -> None:
    real, builtin = assets[name], make_builtin(name, 0)
    assert builtin.coverage == pytest.approx(real.coverage, abs=COVERAGE_TOLERANCE)
    np.testing.assert_allclose(builtin.rest_extents, real.rest_extents, rtol=0.2)
