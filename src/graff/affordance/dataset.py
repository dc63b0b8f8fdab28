"""Stage I data: (image, visible-affordance mask) pairs rendered from the egocentric viewpoint.

Each sample places one object instance on the table at a random yaw, perturbs the
egocentric camera (position and look-at point jittered by a few cm), sometimes poses the hand
at random (it may then occlude the object) and recolours the object, renders the scene at
high resolution and crops it around the object (see :mod:`graff.affordance.view`).
The mask is the set of pixels whose visible surface is the ``object_affordance`` geom in a
segmentation render, so it is occlusion-correct by construction.

On disk (``DIR``)::

    manifest.json      settings, objects, split rule, and one record per sample
    images/ID.png      RGB crop, uint8
    masks/ID.png       visible affordance mask, uint8 0/255
    depth/ID.png       metric depth of the crop, uint16 in units of DEPTH_UNIT_M (0: none)
    meta/ID.json       the sample's record (written last: its presence marks the sample done)

Splits (train/val/test, 80:10:10) are assigned **by instance** by default: the instances of
each object name are ordered by seed and the last 10 % go to test, the 10 % before to val
(at least one each when there are three or more instances), so test shapes are never seen
in training. Objects with fewer than three instances fall back to a split by sample.
``split="test"`` puts every sample in test (evaluation sets: novel categories, ContactDB).

Rendering is resumable (finished samples are skipped; every file is written atomically) and
parallel (each worker process compiles its own scenes and owns its own EGL renderer).
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import re
import time
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from graff import __version__
from graff.affordance.files import read_image, write_png
from graff.affordance.view import CROP_MARGIN, ObjectView, bounding_sphere, render_object_view
from graff.io import read_json, write_json
from graff.objects.asset import ObjectAsset
from graff.objects.builtin import CATEGORIES, builtin_names
from graff.objects.contactdb import contactdb_names
from graff.objects.registry import resolve_object
from graff.sim import entities
from graff.sim.camera import RGBDRenderer

logger = logging.getLogger(__name__)

FORMAT = "graff-affordance-dataset"
FORMAT_VERSION = 1
DEPTH_UNIT_M = 1e-4
"""Depth PNGs store metres / DEPTH_UNIT_M as uint16 (0.1 mm steps, up to 6.5 m)."""
SPLITS = ("train", "val", "test")
SPLIT_RULES = ("instance", "sample", "test")
VIEW_CAMERA = "affordance_view"
"""The movable camera added to each scene for the perturbed egocentric views."""
_OBJECT_GEOMS = ("object_visual", "object_affordance")
_SAMPLE_FILES = (("images", ".png"), ("masks", ".png"), ("depth", ".png"), ("meta", ".json"))
_ARM_SLIDES = {"ARTz": (0.0, 0.35)}
"""Raised-hand range of the arm's vertical slide (m); other joints use their full range."""


@dataclass(frozen=True)
class RenderConfig:
    """How samples are rendered (all recorded in the manifest).

    Attributes:
        image_size: side of the square crops written to disk (pixels).
        render_size: side of the full egocentric render the crop is cut from.
        crop_margin: crop half-width over the projected bounding-sphere radius.
        yaw_range_deg: object yaw, uniform.
        position_jitter_m: egocentric camera position offset, uniform per axis.
        look_jitter_m: offset of the point the camera looks at, uniform per axis.
        hand_pose_probability: chance of a random hand pose (raised arm, random fingers).
        recolour_probability: chance of a random object colour instead of its own.
    """

    image_size: int = 128
    render_size: int = 480
    crop_margin: float = CROP_MARGIN
    yaw_range_deg: tuple[float, float] = (0.0, 180.0)
    position_jitter_m: float = 0.04
    look_jitter_m: float = 0.03
    hand_pose_probability: float = 0.3
    recolour_probability: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "yaw_range_deg", tuple(self.yaw_range_deg))
        if self.image_size < 8 or self.render_size < self.image_size:
            raise ValueError(
                f"need 8 <= image_size <= render_size, got {self.image_size}, {self.render_size}"
            )


@dataclass(frozen=True)
class Instance:
    """One object instance to render: its registry name and the object name it belongs to."""

    object: str
    name: str
    seed: int | None


@dataclass
class _Job:
    """All samples of one instance (one compiled scene), rendered by one worker."""

    instance: Instance
    samples: list[tuple[str, int, str]] = field(default_factory=list)
    """(sample id, sample index, split)."""


# ------------------------------------------------------------------ rendering
class SceneRenderer:
    """One object's grasping scene with a movable egocentric camera."""

    def __init__(self, asset: ObjectAsset, config: RenderConfig) -> None:
        self.asset, self.config = asset, config
        size = config.render_size
        spec = entities.build_grasp_spec(
            asset, mass=asset.mass, scale=asset.scale, render=entities.RenderSettings(size, size)
        )
        spec.worldbody.add_camera(name=VIEW_CAMERA, pos=[0.0, 0.0, 1.0])
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        model, data = self.model, self.data
        mujoco.mj_forward(model, data)
        ego = model.camera(entities.EGO_CAMERA).id
        self._camera = model.camera(VIEW_CAMERA).id
        model.cam_fovy[self._camera] = model.cam_fovy[ego]
        self._ego_position = data.cam_xpos[ego].copy()
        forward = -data.cam_xmat[ego].reshape(3, 3)[:, 2]
        # The egocentric camera's look-at point: where its axis meets the table top.
        self._ego_target = self._ego_position + forward * (
            (entities.TABLE_TOP_Z - self._ego_position[2]) / forward[2]
        )
        hand_joints = [j for j in range(model.njnt) if j != model.joint(entities.OBJECT_JOINT).id]
        self._hand_qpos = model.jnt_qposadr[hand_joints]
        self._hand_range = model.jnt_range[hand_joints].copy()
        for name, limits in _ARM_SLIDES.items():
            self._hand_range[hand_joints.index(model.joint(name).id)] = limits
        self._object_qpos = int(model.jnt_qposadr[model.joint(entities.OBJECT_JOINT).id])
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in _OBJECT_GEOMS]
        self.affordance_geom = ids[1]
        """Geom id of the affordance faces (-1 when the object has none)."""
        self._object_geoms = [i for i in ids if i >= 0]
        self._colour = model.geom_rgba[self._object_geoms[0]].copy()
        self._renderer = RGBDRenderer(model, size, size)

    def close(self) -> None:
        self._renderer.close()

    def render(self, rng: np.random.Generator) -> tuple[ObjectView, dict]:
        """Draw a random view, render it, and return it with its parameters."""
        cfg, model, data = self.config, self.model, self.data
        yaw = float(rng.uniform(*cfg.yaw_range_deg))
        position = self._ego_position + rng.uniform(-1, 1, 3) * cfg.position_jitter_m
        target = self._ego_target + rng.uniform(-1, 1, 3) * cfg.look_jitter_m
        hand_posed = bool(rng.random() < cfg.hand_pose_probability)
        recoloured = bool(rng.random() < cfg.recolour_probability)
        hand = rng.uniform(self._hand_range[:, 0], self._hand_range[:, 1])
        colour = np.append(rng.uniform(0.1, 1.0, 3), 1.0)

        mujoco.mj_resetData(model, data)
        if hand_posed:
            data.qpos[self._hand_qpos] = hand
        adr = self._object_qpos
        data.qpos[adr : adr + 3] = [0.0, 0.0, entities.TABLE_TOP_Z]
        half = np.deg2rad(yaw) / 2
        data.qpos[adr + 3 : adr + 7] = [np.cos(half), 0.0, 0.0, np.sin(half)]
        model.geom_rgba[self._object_geoms] = colour if recoloured else self._colour
        rotation = entities.look_at_xyaxes(position, target).reshape(2, 3)
        matrix = np.column_stack([rotation[0], rotation[1], np.cross(rotation[0], rotation[1])])
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, matrix.ravel())
        model.cam_pos[self._camera], model.cam_quat[self._camera] = position, quat
        mujoco.mj_forward(model, data)

        body = model.body(entities.OBJECT_BODY).id
        sphere = bounding_sphere(
            self.asset, self.asset.scale, data.xpos[body], data.xmat[body].reshape(3, 3)
        )
        view = render_object_view(
            self._renderer, data, VIEW_CAMERA, sphere, cfg.image_size, cfg.crop_margin,
            segmentation=True,
        )  # fmt: skip
        params = {
            "yaw_deg": yaw,
            "hand_posed": hand_posed,
            "recoloured": recoloured,
            "camera": {
                "position": view.pose.position.tolist(),
                "rotation": view.pose.rotation.tolist(),
                "K": view.K.tolist(),
            },
            "crop": view.window.to_dict(),
            "object_position": data.xpos[body].tolist(),
            "object_rotation": data.xmat[body].reshape(3, 3).tolist(),
        }
        return view, params

    def affordance_mask(self, view: ObjectView) -> np.ndarray:
        """Pixels whose visible surface is the affordance geom."""
        return view.geoms == self.affordance_geom

    def object_mask(self, view: ObjectView) -> np.ndarray:
        """Pixels whose visible surface belongs to the object (its silhouette, unoccluded)."""
        assert view.geoms is not None  # the scene renders with segmentation
        return np.isin(view.geoms, self._object_geoms)


OBJECT_GROUPS = ("seen", "novel", "contactdb")
"""Names standing for several objects in :func:`expand_objects`."""


def expand_objects(names: Sequence[str], contactdb_root: str | Path | None = None) -> list[str]:
    """Object names with the groups expanded: ``seen`` and ``novel`` (the built-in
    categories of that split) and ``contactdb`` (every ContactDB object found)."""
    out: list[str] = []
    for name in names:
        if name in ("seen", "novel"):
            out += [c for c in builtin_names() if CATEGORIES[c].split == name]
        elif name == "contactdb":
            found = contactdb_names(contactdb_root)
            if not found:
                raise FileNotFoundError(
                    "no ContactDB objects found (set GRAFF_CONTACTDB or --contactdb-root)"
                )
            out += [f"contactdb:{c}" for c in found]
        else:
            out.append(name)
    return list(dict.fromkeys(out))


def sample_rng(seed: int, object_name: str, index: int) -> np.random.Generator:
    """The random stream of one sample: a function of the seed, object name and index only."""
    return np.random.default_rng([seed, zlib.crc32(object_name.encode()), index])


# ---------------------------------------------------------------- dataset I/O
def render_dataset(
    objects: Sequence[str],
    out_dir: str | Path,
    n_per_object: int = 200,
    seed: int = 0,
    image_size: int = 128,
    workers: int = 1,
    instances: int = 10,
    split: str = "instance",
    contactdb_root: str | Path | None = None,
    render: RenderConfig | None = None,
    progress: bool = True,
) -> dict:
    """Render ``n_per_object`` samples of each object into ``out_dir``; return the manifest.

    A built-in category named without a seed (``"mug"``) is rendered as ``instances``
    instances (seeds 0 .. instances-1, samples spread over them round-robin); any other
    name (``"mug-3"``, ``"contactdb:mug"``, a path) is one instance. ``split`` is one of
    :data:`SPLIT_RULES` (see the module docstring). ``render`` overrides ``image_size``.
    Rerunning with the same arguments resumes an interrupted run.
    """
    if not objects:
        raise ValueError("render_dataset: no objects given")
    if split not in SPLIT_RULES:
        raise ValueError(f"unknown split rule {split!r}; allowed: {', '.join(SPLIT_RULES)}")
    if n_per_object < 1 or instances < 1:
        raise ValueError("n_per_object and instances must be at least 1")
    for name in objects:  # a bad name fails now, before a manifest claims the folder
        if name not in builtin_names():
            resolve_object(name, contactdb_root=contactdb_root)
    config = render or RenderConfig(image_size=image_size)
    out = Path(out_dir)
    settings = {
        "seed": seed,
        "objects": list(objects),
        "n_per_object": n_per_object,
        "instances": instances,
        "split_rule": split,
        "contactdb_root": None if contactdb_root is None else str(contactdb_root),
        "render": asdict(config),
    }
    previous = _previous_manifest(out, settings)
    if previous is not None and previous.get("complete"):
        return previous
    started = time.perf_counter()
    for sub in ("images", "masks", "depth", "meta"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    write_json(out / "manifest.json", _manifest_head(settings) | {"complete": False})

    jobs = _plan(objects, n_per_object, instances, split, seed)
    todo = [job for job in jobs if any(not _is_done(out, sid) for sid, _, _ in job.samples)]
    total = sum(len(job.samples) for job in jobs)
    done = total - sum(len(job.samples) for job in todo)
    args = [(job, out, seed, config, contactdb_root) for job in todo]
    with tqdm(total=total, initial=done, desc="render", unit="img", disable=not progress) as bar:
        for count in _map(_render_job, args, workers):
            bar.update(count)

    records = [read_json(out / "meta" / f"{sid}.json") for job in jobs for sid, _, _ in job.samples]
    manifest = _manifest_head(settings) | {
        "complete": True,
        "objects": _object_table(jobs, records),
        "counts": {s: sum(r["split"] == s for r in records) for s in SPLITS},
        "render_time_s": round(time.perf_counter() - started, 1),
        "samples": records,
    }
    write_json(out / "manifest.json", manifest)
    return manifest


def _manifest_head(settings: dict) -> dict:
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "graff_version": __version__,
        "image_size": settings["render"]["image_size"],
        "depth_unit_m": DEPTH_UNIT_M,
        "split_by": {
            "instance": "instance (objects with < 3 instances: by sample)",
            "sample": "sample",
            "test": "all test",
        }[settings["split_rule"]],
        "settings": settings,
    }


def _previous_manifest(out: Path, settings: dict) -> dict | None:
    """The manifest already in ``out`` (None if none); an error if its settings differ."""
    path = out / "manifest.json"
    if not path.is_file():
        return None
    previous = read_json(path)
    if previous.get("settings") != json.loads(json.dumps(settings)):
        raise ValueError(
            f"{path}: this folder holds a dataset rendered with other settings; "
            "use another --out or the same arguments to resume"
        )
    return previous


def _plan(
    objects: Sequence[str], n_per_object: int, instances: int, split: str, seed: int
) -> list[_Job]:
    """One job per instance, with its samples' ids, indices and splits."""
    jobs: list[_Job] = []
    for name in objects:
        if name in builtin_names():
            group = [Instance(name, name if k == 0 else f"{name}-{k}", k) for k in range(instances)]
        else:
            group = [Instance(name, name, None)]
        rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
        splits = _sample_splits(split, len(group), n_per_object, rng)
        object_jobs = [_Job(instance) for instance in group]
        for k in range(n_per_object):
            object_jobs[k % len(group)].samples.append((f"{_slug(name)}_{k:05d}", k, splits[k]))
        jobs += [job for job in object_jobs if job.samples]
    return jobs


def _sample_splits(
    rule: str, n_instances: int, n_samples: int, rng: np.random.Generator
) -> list[str]:
    """Split of each sample of one object (sample k shows instance k mod n_instances)."""
    if rule == "test":
        return ["test"] * n_samples
    if rule == "instance" and n_instances >= 3:
        per_instance = _split_80_10_10(n_instances)
        return [per_instance[k % n_instances] for k in range(n_samples)]
    per_rank = _split_80_10_10(n_samples)
    return [per_rank[r] for r in rng.permutation(n_samples)]


def _split_80_10_10(n: int) -> list[str]:
    """n items in train/val/test order, 80:10:10 (at least one val and test when n >= 3)."""
    n_held = max(1, round(0.1 * n)) if n >= 3 else 0
    return ["train"] * (n - 2 * n_held) + ["val"] * n_held + ["test"] * n_held


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _object_table(jobs: list[_Job], records: list[dict]) -> list[dict]:
    table: dict[str, dict] = {}
    for job in jobs:
        inst = job.instance
        split = next(r for r in records if r["instance"] == inst.name)
        row = table.setdefault(inst.object, {
            "name": inst.object, "category": split["category"],
            "object_split": split["object_split"], "instances": [],
        })  # fmt: skip
        row["instances"].append({"name": inst.name, "seed": inst.seed})
    return list(table.values())


def _is_done(out: Path, sample_id: str) -> bool:
    return all((out / sub / f"{sample_id}{ext}").is_file() for sub, ext in _SAMPLE_FILES)


def _map(fn, args: list, workers: int) -> Iterator[int]:
    """``fn`` over ``args`` in ``workers`` spawned processes (in this one when workers <= 1)."""
    if workers <= 1 or len(args) <= 1:
        yield from map(fn, args)
        return
    context = multiprocessing.get_context("spawn")
    with context.Pool(min(workers, len(args))) as pool:
        yield from pool.imap_unordered(fn, args)


def _render_job(args: tuple[_Job, Path, int, RenderConfig, str | Path | None]) -> int:
    """Render the missing samples of one instance; returns how many samples it covers."""
    job, out, seed, config, contactdb_root = args
    missing = [s for s in job.samples if not _is_done(out, s[0])]
    if not missing:
        return len(job.samples)
    asset = resolve_object(job.instance.name, contactdb_root=contactdb_root)
    scene = SceneRenderer(asset, config)
    try:
        for sample_id, index, split in missing:
            view, params = scene.render(sample_rng(seed, job.instance.object, index))
            mask = scene.affordance_mask(view)
            record = {
                "id": sample_id,
                "object": job.instance.object,
                "instance": job.instance.name,
                "category": asset.category,
                "object_split": asset.split,
                "split": split,
                "index": index,
                "image": f"images/{sample_id}.png",
                "mask": f"masks/{sample_id}.png",
                "depth": f"depth/{sample_id}.png",
                "affordance_pixels": int(mask.sum()),
                "object_pixels": int(scene.object_mask(view).sum()),
                **params,
            }
            write_png(out / record["image"], view.rgb)
            write_png(out / record["mask"], mask.astype(np.uint8) * 255)
            write_png(out / record["depth"], encode_depth(view.depth))
            write_json(out / "meta" / f"{sample_id}.json", record)
    finally:
        scene.close()
    return len(job.samples)


def encode_depth(depth: np.ndarray) -> np.ndarray:
    """Metric depth to uint16 steps of :data:`DEPTH_UNIT_M` (0 where out of range)."""
    steps = np.round(np.asarray(depth, dtype=np.float64) / DEPTH_UNIT_M)
    return np.where((steps > 0) & (steps < 2**16), steps, 0).astype(np.uint16)


def decode_depth(encoded: np.ndarray) -> np.ndarray:
    """uint16 depth steps back to metres (float32; 0 means no depth)."""
    return (encoded.astype(np.float64) * DEPTH_UNIT_M).astype(np.float32)


# ------------------------------------------------------------------- loading
@dataclass
class SplitData:
    """The samples of one split, loaded into memory."""

    images: np.ndarray
    """(N, S, S, 3) uint8."""
    masks: np.ndarray
    """(N, S, S) bool."""
    records: list[dict]
    """Manifest records, in the same order."""

    def __len__(self) -> int:
        return len(self.records)


def load_manifest(data_dir: str | Path) -> dict:
    """The manifest of a finished dataset, with one-line errors for anything wrong."""
    folder = Path(data_dir)
    path = folder / "manifest.json"
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such dataset folder")
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: missing (not a dataset folder; make one with 'graff affordance render')"
        )
    manifest = read_json(path)
    if manifest.get("format") != FORMAT or not isinstance(manifest.get("samples"), list):
        if manifest.get("format") == FORMAT and manifest.get("complete") is False:
            raise ValueError(
                f"{path}: rendering did not finish; rerun the same render command to resume"
            )
        raise ValueError(f"{path}: not a {FORMAT} manifest (no 'format' or 'samples')")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path}: format_version {manifest.get('format_version')} is not supported "
            f"(expected {FORMAT_VERSION})"
        )
    return manifest


def load_split(data_dir: str | Path, split: str) -> SplitData:
    """Load the images and masks of one split (``train``, ``val``, ``test`` or ``all``)."""
    if split not in (*SPLITS, "all"):
        raise ValueError(f"unknown split {split!r}; allowed: {', '.join(SPLITS)}, all")
    folder = Path(data_dir)
    manifest = load_manifest(folder)
    records = [r for r in manifest["samples"] if split == "all" or r["split"] == split]
    if not records:
        counts = ", ".join(f"{k} {v}" for k, v in manifest.get("counts", {}).items())
        raise ValueError(f"{folder / 'manifest.json'}: no {split} samples ({counts})")
    size = int(manifest["image_size"])
    images = np.empty((len(records), size, size, 3), dtype=np.uint8)
    masks = np.empty((len(records), size, size), dtype=bool)
    for k, record in enumerate(records):
        image_path, mask_path = folder / record["image"], folder / record["mask"]
        image = read_image(image_path, mode="RGB")
        mask = read_image(mask_path, mode="L")
        if image.shape[:2] != (size, size):
            raise ValueError(
                f"{image_path}: image is {image.shape[1]}x{image.shape[0]}, "
                f"the manifest says {size}x{size}"
            )
        if mask.shape != image.shape[:2]:
            raise ValueError(
                f"{mask_path}: mask is {mask.shape[1]}x{mask.shape[0]} but its image "
                f"{image_path.name} is {image.shape[1]}x{image.shape[0]}"
            )
        images[k], masks[k] = image, mask > 127
    return SplitData(images, masks, records)


def load_depth(data_dir: str | Path, record: dict) -> np.ndarray:
    """Metric depth (S, S) float32 of one sample."""
    return decode_depth(read_image(Path(data_dir) / record["depth"], mode=None))
