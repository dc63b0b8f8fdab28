"""Yaw symmetry: a turned symmetric shape hides a one-sided contact map, not a ring."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from graff.cli import main
from graff.objects.asset import ObjectAsset
from graff.objects.symmetry import (
    best_threshold_iou,
    symmetry_row,
    turned_vertices,
    yaw_blind_iou,
    yaw_symmetry_error,
)


def _asset(mesh: trimesh.Trimesh, contact: np.ndarray | None, yaws=(0.0, 360.0)) -> ObjectAsset:
    return ObjectAsset(
        name="shape", category="shape", split="novel", visual=mesh, pieces=[mesh.copy()],
        contact=contact, yaw_range_deg=yaws,
    )  # fmt: skip


def _cylinder() -> trimesh.Trimesh:
    mesh = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=72)
    mesh.apply_translation([0.01, -0.02, 0.05])  # the axis is not at the origin
    return mesh


def test_a_one_sided_map_on_a_cylinder_cannot_be_told_but_a_band_can():
    mesh = _cylinder()
    vertices = np.asarray(mesh.vertices)
    one_side = (vertices[:, 0] > 0.01 + 0.02).astype(float)  # a strip on the +x side
    band = (vertices[:, 2] > 0.05).astype(float)  # the upper half all round
    assert yaw_symmetry_error(_asset(mesh, one_side)) < 1e-3
    assert yaw_blind_iou(_asset(mesh, one_side)) < 0.5
    assert yaw_blind_iou(_asset(mesh, band)) == pytest.approx(1.0)
    # Over no turn at all the map is known exactly.
    assert yaw_blind_iou(_asset(mesh, one_side), turns=1, yaw_range_deg=(90.0, 90.0)) == 1.0


def test_a_box_is_far_from_symmetric_about_the_vertical():
    box = trimesh.creation.box([0.2, 0.02, 0.02])
    error = yaw_symmetry_error(_asset(box, None))
    assert error > 0.02  # centimetres for a 20-cm bar
    assert yaw_symmetry_error(_asset(box, None), yaw_range_deg=(0.0, 0.0)) == 0.0


def test_turns_span_the_yaw_range_and_a_full_turn_once():
    mesh = _cylinder()
    half = turned_vertices(_asset(mesh, None, yaws=(180.0, 360.0)), turns=3)
    first = int(np.argmax(np.asarray(mesh.vertices)[:, 0]))  # on the rim
    point = np.asarray(mesh.vertices)[first]
    assert np.allclose(half[0, first], point)  # the first turn is none
    centre = np.array([0.01, -0.02])
    turned = half[2, first, :2] - centre  # the last is the range's width: 180 degrees
    assert np.allclose(turned, -(point[:2] - centre), atol=1e-6)
    full = turned_vertices(_asset(mesh, None), turns=4)
    assert not np.allclose(full[-1], full[0])  # 0, 90, 180, 270: 360 is not repeated
    with pytest.raises(ValueError, match="turns must be >= 1"):
        turned_vertices(_asset(mesh, None), turns=0)


def test_best_threshold_takes_whole_groups_of_tied_scores():
    truth = np.array([True, True, False, False])
    weights = np.ones(4)
    assert best_threshold_iou(np.array([0.9, 0.8, 0.1, 0.0]), truth, weights) == 1.0
    # Tied scores are taken together: the best is all four (IoU 0.5) or none of them.
    assert best_threshold_iou(np.full(4, 0.5), truth, weights) == 0.5


def test_objects_without_a_region_have_no_yaw_blind_iou():
    mesh = _cylinder()
    with pytest.raises(ValueError, match="no contact map"):
        yaw_blind_iou(_asset(mesh, None))
    with pytest.raises(ValueError, match=r"region .* is empty"):
        yaw_blind_iou(_asset(mesh, np.zeros(len(mesh.vertices))))
    assert symmetry_row(_asset(mesh, None))["yaw_blind_iou"] is None


def test_cli_prints_and_writes_each_object(tmp_path, capsys):
    out = tmp_path / "symmetry.json"
    assert main(["objects", "symmetry", "door_knob", "hammer", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "door_knob" in printed and "hammer" in printed
    rows = json.loads(out.read_text())["symmetry"]
    # A knob is turned about its own axis; a hammer is not.
    assert (
        rows["door_knob"]["yaw_symmetry_error_cm"] < 0.5 < rows["hammer"]["yaw_symmetry_error_cm"]
    )
