"""Shared shapes of the built-in objects, and settling into a rest pose."""

import numpy as np
import pytest
import trimesh
from trimesh.transformations import rotation_matrix

from graff.objects.parts import Part, box
from graff.objects.shapes import loop, rest_rotation, settle, sweep, vessel_base, vessel_wall


def _support_normal(parts: list[Part]) -> np.ndarray:
    """Normal of the object's lowest hull face (-z when it rests on a face)."""
    shape = trimesh.convex.convex_hull(np.vstack([p.mesh.vertices for p in parts]))
    return shape.face_normals[np.argmin(shape.triangles_center[:, 2])]


def test_settle_lays_a_tilted_box_flat_and_keeps_its_heading() -> None:
    tilted = box((0.2, 0.05, 0.02)).apply_transform(rotation_matrix(0.3, (1, 0, 0)))
    (settled,) = settle([Part("bar", tilted)])
    np.testing.assert_allclose(np.sort(settled.mesh.extents), [0.02, 0.05, 0.2], atol=1e-9)
    assert settled.mesh.extents[0] == pytest.approx(0.2), "long axis still along x"


def test_settle_topples_an_overhanging_object_onto_its_side() -> None:
    # A thin upright plate with a heavy block cantilevered at its top falls over.
    plate = Part("plate", box((0.01, 0.05, 0.2)).apply_translation((0, 0, 0.1)))
    block = Part("block", box((0.1, 0.05, 0.05)).apply_translation((0.05, 0, 0.175)))
    settled = settle([plate, block])
    assert max(p.mesh.extents[2] for p in settled) < 0.15, "no longer standing"
    assert _support_normal(settled)[2] == pytest.approx(-1.0, abs=1e-6)


def test_rest_rotation_of_a_resting_object_is_the_identity() -> None:
    flat = Part("slab", box((0.1, 0.05, 0.01)))
    np.testing.assert_allclose(rest_rotation([flat]), np.eye(4))


def test_vessel_is_hollow_and_pieces_are_convex() -> None:
    profile = np.array([[0.04, 0.0], [0.045, 0.09]])
    walls, base = vessel_wall(profile, 0.004, count=10), vessel_base(profile, 0.004, 0.006)
    assert len(walls) == 10
    assert all(w.is_watertight and w.is_volume for w in [*walls, base])
    inside = np.array([[0.0, 0.0, 0.05], [0.03, 0.0, 0.05]])
    assert not any(w.contains(inside).any() for w in walls) and not base.contains(inside).any()
    mid = np.radians(18)  # the middle of the first of 10 segments
    assert walls[0].contains([[0.041 * np.cos(mid), 0.041 * np.sin(mid), 0.05]])[0], "solid wall"


def test_sweeps_follow_the_path() -> None:
    bar = sweep(np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0.05, 0]]), np.array(
        [[-0.01, -0.005], [0.01, -0.005], [0.01, 0.005], [-0.01, 0.005]]
    ))  # fmt: skip
    assert len(bar) == 2
    np.testing.assert_allclose(bar[0].bounds[:, 2], [-0.005, 0.005], atol=1e-9)
    ring = loop((0.0, 0.0, 0.004), (0.02, 0.015), 0.004, 0.008, segments=8)
    assert len(ring) == 8 and all(p.is_watertight for p in ring)
    lo, hi = (
        np.min([p.bounds[0] for p in ring], axis=0),
        np.max([p.bounds[1] for p in ring], axis=0),
    )
    np.testing.assert_allclose([lo[2], hi[2]], [0.0, 0.008], atol=1e-9)
    assert hi[0] == pytest.approx(0.022, abs=1e-3) and hi[1] == pytest.approx(0.017, abs=1e-3)
