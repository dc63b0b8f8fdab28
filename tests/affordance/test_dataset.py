"""Rendered Stage I data: determinism, resuming, mask/image alignment, loading errors."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

from graff.affordance.dataset import (
    SceneRenderer,
    _plan,
    expand_objects,
    load_depth,
    load_manifest,
    load_split,
    plan_counts,
    sample_rng,
    time_rendering,
)
from graff.affordance.files import read_image
from graff.objects.builtin import CATEGORIES
from graff.objects.registry import resolve_object
from graff.sim.camera import CameraPose, project

from .conftest import TINY_RENDER, render_tiny


def read_all(folder, sub):
    return {p.name: np.asarray(Image.open(p)) for p in sorted((folder / sub).glob("*.png"))}


def interrupt(folder):
    """Make a finished dataset look like one whose rendering was interrupted."""
    manifest = load_manifest(folder)
    del manifest["samples"]
    manifest["complete"] = False
    (folder / "manifest.json").write_text(json.dumps(manifest))


def test_manifest_records_split_cameras_and_version(tiny_data):
    manifest = load_manifest(tiny_data)
    assert manifest["complete"] and manifest["image_size"] == 64
    assert manifest["counts"] == {"train": 4, "val": 2, "test": 2}
    assert manifest["split_by"] == "sample" and manifest["graff_version"]
    sample = manifest["samples"][0]
    assert np.asarray(sample["camera"]["K"]).shape == (3, 3)
    assert np.asarray(sample["camera"]["rotation"]).shape == (3, 3)
    # Each object is posed as the grasping task starts it: within its own yaw range (the
    # built-in mug's is 180-360 degrees, its handle turned towards the hand).
    ranges = {r["object"]: resolve_object(r["object"]).yaw_range_deg for r in manifest["samples"]}
    assert ranges["mug"] == (180.0, 360.0)
    for record in manifest["samples"]:
        low, high = ranges[record["object"]]
        assert low <= record["yaw_deg"] <= high


def test_same_seed_gives_the_same_data_with_any_worker_count(tiny_data, tiny_objects, tmp_path):
    render_tiny(tmp_path / "again", tiny_objects, workers=2)
    for sub in ("images", "masks", "depth"):
        first, second = read_all(tiny_data, sub), read_all(tmp_path / "again", sub)
        assert first.keys() == second.keys() and len(first) == 8
        for name in first:
            np.testing.assert_array_equal(first[name], second[name], err_msg=f"{sub}/{name}")


def test_rendering_resumes_where_it_stopped(tiny_data, tiny_objects, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(tiny_data, copy)
    interrupt(copy)
    (copy / "images" / "mug_00001.png").unlink()
    (copy / "meta" / "mug_00001.json").unlink()
    kept = copy / "masks" / "mug_00002.png"
    stamp = kept.stat().st_mtime_ns
    render_tiny(copy, tiny_objects)
    assert kept.stat().st_mtime_ns == stamp  # finished samples are not rendered again
    np.testing.assert_array_equal(
        read_image(copy / "images" / "mug_00001.png", "RGB"),
        read_image(tiny_data / "images" / "mug_00001.png", "RGB"),
    )
    assert load_manifest(copy)["samples"] == load_manifest(tiny_data)["samples"]
    assert render_tiny(copy, tiny_objects) == load_manifest(copy)  # finished: nothing to do


def test_resuming_with_other_settings_is_refused(tiny_data, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(tiny_data, copy)
    with pytest.raises(ValueError, match="other settings"):
        render_tiny(copy, ["mug"])


def test_a_dataset_from_before_a_render_setting_resumes(tiny_data, tiny_objects, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(tiny_data, copy)
    manifest = load_manifest(copy)
    del manifest["settings"]["render"]["views"]  # as written before the option existed
    (copy / "manifest.json").write_text(json.dumps(manifest))
    assert render_tiny(copy, tiny_objects)["samples"] == manifest["samples"]


def _camera_angles(params: dict) -> tuple[float, float]:
    """Azimuth and elevation (degrees) of a view's camera seen from the object."""
    offset = np.asarray(params["camera"]["position"]) - np.asarray(params["object_position"])
    azimuth = np.degrees(np.arctan2(offset[1], offset[0])) % 360
    return float(azimuth), float(np.degrees(np.arcsin(offset[2] / np.linalg.norm(offset))))


def test_around_views_circle_the_object_and_egocentric_ones_stay_put():
    asset = resolve_object("mug")
    angles = {}
    for views in ("egocentric", "around"):
        scene = SceneRenderer(asset, replace(TINY_RENDER, views=views))
        try:
            rendered = [scene.render(sample_rng(0, "mug", k)) for k in range(12)]
        finally:
            scene.close()
        for view, _ in rendered:  # the object is in every crop
            assert (view.geoms >= 0).any()
        angles[views] = np.array([_camera_angles(params) for _, params in rendered])
    ego, around = angles["egocentric"], angles["around"]
    assert np.ptp(ego[:, 0]) < 45  # one camera, jittered by a few cm
    assert len({int(a // 90) for a in around[:, 0]}) == 4  # every side of the object
    assert around[:, 1].min() > 15 and around[:, 1].max() < 75  # 20-70 degrees, jittered


def test_an_unknown_view_set_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown views 'behind'; allowed: egocentric, around"):
        replace(TINY_RENDER, views="behind")


def test_a_bad_object_name_fails_before_the_folder_is_claimed(tmp_path):
    with pytest.raises(ValueError, match="unknown object 'mgu'"):
        render_tiny(tmp_path / "data", ["mug", "mgu"])
    assert not (tmp_path / "data").exists()  # the corrected command can use the same --out


def test_mask_is_the_visible_affordance_inside_the_silhouette(tiny_data, tiny_objects):
    manifest = load_manifest(tiny_data)
    asset = resolve_object("mug")
    scene = SceneRenderer(asset, TINY_RENDER)
    try:
        for record in (r for r in manifest["samples"] if r["object"] == "mug"):
            view, _ = scene.render(sample_rng(3, "mug", record["index"]))
            mask = read_image(tiny_data / record["mask"], "L") > 127
            np.testing.assert_array_equal(mask, scene.affordance_mask(view))
            silhouette = scene.object_mask(view)
            assert mask.any() and not (mask & ~silhouette).any()
            _check_visible_affordance_vertices_land_in_mask(asset, record, mask, tiny_data)
    finally:
        scene.close()


def _check_visible_affordance_vertices_land_in_mask(asset, record, mask, folder):
    """Affordance vertices seen by the camera (projected depth = rendered depth) fall on
    the mask; vertices away from the region fall off it."""
    pose = CameraPose(np.asarray(record["camera"]["position"]),
                      np.asarray(record["camera"]["rotation"]))  # fmt: skip
    K = np.asarray(record["camera"]["K"])
    rotation = np.asarray(record["object_rotation"])
    vertices = np.asarray(asset.visual.vertices) @ rotation.T + record["object_position"]
    depth = load_depth(folder, record)
    pixels, z = project(vertices, pose, K)
    cols, rows = np.floor(pixels).astype(int).T
    size = mask.shape[0]
    inside = (cols >= 0) & (cols < size) & (rows >= 0) & (rows < size)
    seen = np.zeros(len(vertices), dtype=bool)
    seen[inside] = np.abs(depth[rows[inside], cols[inside]] - z[inside]) < 0.001
    region = asset.affordance_mask
    # Vertices whose neighbours are all in the region vs. all outside it (not its border).
    interior = np.ones(len(vertices), dtype=bool)
    exterior = np.ones(len(vertices), dtype=bool)
    for face in np.asarray(asset.visual.faces):
        interior[face] &= region[face].all()
        exterior[face] &= ~region[face].any()
    # A vertex falls within a pixel of the mask (pixels are sampled at their centres); a few
    # share their spot with a coincident surface of the other geom (z-fighting).
    near_mask = ndimage.binary_dilation(mask)[rows[seen], cols[seen]]
    deep_in_mask = ndimage.binary_erosion(mask)[rows[seen], cols[seen]]
    assert interior[seen].sum() >= 5 and near_mask[interior[seen]].mean() > 0.8
    assert deep_in_mask[exterior[seen]].mean() < 0.05


def test_split_by_instance_keeps_test_shapes_out_of_training():
    jobs = _plan(["mug"], n_per_object=20, instances=10, split="instance", seed=0)
    splits = {job.instance.name: {s for _, _, s in job.samples} for job in jobs}
    assert all(len(s) == 1 for s in splits.values())
    assert [next(iter(splits[f"mug-{k}"])) for k in (7, 8, 9)] == ["train", "val", "test"]


def test_groups_expand_to_the_builtin_splits():
    seen = expand_objects(["seen"])
    assert len(seen) == 16 and all(CATEGORIES[n].split == "seen" for n in seen)
    assert expand_objects(["novel", "mug", "novel"]) == [
        *[n for n in CATEGORIES if CATEGORIES[n].split == "novel"],
        "mug",
    ]


# ----------------------------------------------------------------- bad input
def test_empty_folder_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"manifest\.json"):
        load_split(tmp_path, "train")
    with pytest.raises(FileNotFoundError, match="no such dataset folder"):
        load_split(tmp_path / "missing", "train")


def test_corrupt_manifest_is_a_clear_error(tmp_path):
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"manifest.json: invalid JSON"):
        load_split(tmp_path, "train")
    (tmp_path / "manifest.json").write_text(json.dumps({"hello": 1}))
    with pytest.raises(ValueError, match="not a graff-affordance-dataset manifest"):
        load_split(tmp_path, "train")


def test_dataset_without_samples_is_a_clear_error(tiny_data, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(tiny_data, copy)
    manifest = load_manifest(copy)
    manifest["samples"], manifest["counts"] = [], {"train": 0, "val": 0, "test": 0}
    (copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"manifest.json: no train samples \(train 0"):
        load_split(copy, "train")


def test_corrupt_image_is_a_clear_error(tiny_data, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(tiny_data, copy)
    record = next(r for r in load_manifest(copy)["samples"] if r["split"] == "train")
    (copy / record["image"]).write_bytes(b"not a png")
    with pytest.raises(ValueError, match=f"{record['id']}.png: cannot be read as an image"):
        load_split(copy, "train")


def test_image_and_mask_size_mismatch_is_a_clear_error(tiny_data, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(tiny_data, copy)
    record = next(r for r in load_manifest(copy)["samples"] if r["split"] == "val")
    Image.fromarray(np.zeros((32, 32), dtype=np.uint8)).save(copy / record["mask"])
    with pytest.raises(ValueError, match=r"mask is 32x32 but its image .* is 64x64"):
        load_split(copy, "val")


def test_unfinished_render_is_a_clear_error(tiny_data, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(tiny_data, copy)
    interrupt(copy)
    with pytest.raises(ValueError, match="did not finish"):
        load_split(copy, "train")


def test_plan_counts_match_what_is_rendered(tiny_data, tiny_objects):
    manifest = json.loads((tiny_data / "manifest.json").read_text())
    counts = plan_counts(tiny_objects, 4, 1, "sample", seed=3)
    assert {split: counts[split] for split in ("train", "val", "test")} == manifest["counts"]
    assert counts["instances"] == len(tiny_objects)


def test_time_rendering_times_a_scene_and_its_samples(tmp_path):
    timings = time_rendering(["mug"], tmp_path, samples=2, config=TINY_RENDER)
    assert set(timings) == {"worker", "instance", "image"}
    assert timings["instance"] > 0 and timings["image"] > 0 and timings["worker"] >= 0
    assert len(list((tmp_path / "job0" / "images").glob("*.png"))) == 3  # warm-up and two
