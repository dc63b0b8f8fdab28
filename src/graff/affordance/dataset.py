"""Stage I data: (image, visible-affordance mask) pairs rendered from the egocentric viewpoint.

This module plans a dataset (which instances, how many samples, which split each goes to)
and renders it in worker processes; one sample's scene and view are
:mod:`graff.affordance.scene`, the files on disk :mod:`graff.affordance.storage`.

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
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np
from tqdm import tqdm

from graff import __version__
from graff.affordance.config import IMAGE_SIZE
from graff.affordance.files import write_png
from graff.affordance.scene import RenderConfig, SceneRenderer
from graff.affordance.storage import (
    DEPTH_UNIT_M,
    FORMAT,
    FORMAT_VERSION,
    SAMPLE_FILES,
    SPLITS,
    SplitData,
    decode_depth,
    encode_depth,
    load_depth,
    load_manifest,
    load_split,
)
from graff.io import read_json, write_json
from graff.objects.builtin import CATEGORIES, builtin_names
from graff.objects.contactdb import contactdb_names
from graff.objects.registry import resolve_object

logger = logging.getLogger(__name__)

SPLIT_RULES = ("instance", "sample", "test")
_A = TypeVar("_A")
_R = TypeVar("_R")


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
    image_size: int = IMAGE_SIZE,
    workers: int = 1,
    instances: int = 10,
    split: str = "instance",
    contactdb_root: str | Path | None = None,
    render: RenderConfig | None = None,
    progress: bool = True,
    views: str = "egocentric",
) -> dict:
    """Render ``n_per_object`` samples of each object into ``out_dir``; return the manifest.

    A built-in category named without a seed (``"mug"``) is rendered as ``instances``
    instances (seeds 0 .. instances-1, samples spread over them round-robin); any other
    name (``"mug-3"``, ``"contactdb:mug"``, a path) is one instance. ``render`` overrides
    ``image_size`` and ``views``. Rerunning with the same arguments resumes an interrupted run.

    Args:
        objects: object names (see :func:`expand_objects` for the groups).
        out_dir: the dataset folder.
        n_per_object: samples per named object, spread over its instances.
        seed: seed of the random views.
        image_size: side of the square crops in pixels.
        workers: render processes.
        instances: instances (seeds 0 to I-1) of each built-in category named without a seed.
        split: train/val/test 80:10:10 by ``instance`` or by ``sample``, or everything in
            ``test`` (evaluation sets); one of :data:`SPLIT_RULES`.
        contactdb_root: the ContactDB folder (default: ``../shared/contactdb`` or
            ``GRAFF_CONTACTDB``).
        render: camera and image settings.
        progress: show a progress bar.
        views: the view set, one of :data:`graff.affordance.config.VIEW_SETS`.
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
    config = render or RenderConfig(image_size=image_size, views=views)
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
    stored = previous.get("settings")
    if isinstance(stored, dict) and isinstance(stored.get("render"), dict):
        # render settings added since a dataset was written take their defaults
        stored["render"] = {**json.loads(json.dumps(asdict(RenderConfig()))), **stored["render"]}
    if stored != json.loads(json.dumps(settings)):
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
    return all((out / sub / f"{sample_id}{ext}").is_file() for sub, ext in SAMPLE_FILES)


def _map(fn: Callable[[_A], _R], args: list[_A], workers: int) -> Iterator[_R]:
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
        for sample in missing:
            _write_sample(scene, job.instance, out, seed, sample)
    finally:
        scene.close()
    return len(job.samples)


def _write_sample(
    scene: SceneRenderer, instance: Instance, out: Path, seed: int, sample: tuple[str, int, str]
) -> None:
    """Render one sample of ``instance`` and write its image, mask, depth and record."""
    sample_id, index, split = sample
    view, params = scene.render(sample_rng(seed, instance.object, index))
    mask = scene.affordance_mask(view)
    record = {
        "id": sample_id,
        "object": instance.object,
        "instance": instance.name,
        "category": scene.asset.category,
        "object_split": scene.asset.split,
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


def plan_counts(
    objects: Sequence[str], n_per_object: int, instances: int, split: str, seed: int = 0
) -> dict[str, int]:
    """What :func:`render_dataset` would render, without rendering: the number of
    ``instances`` (scenes built) and of samples in each split."""
    jobs = _plan(objects, n_per_object, instances, split, seed)
    splits = [s for job in jobs for _, _, s in job.samples]
    return {"instances": len(jobs), **{name: splits.count(name) for name in SPLITS}}


def time_rendering(
    names: Sequence[str],
    out_dir: str | Path,
    samples: int = 2,
    config: RenderConfig | None = None,
    workers: int = 1,
) -> dict[str, float]:
    """Time rendering as :func:`render_dataset` does it: one job per object of ``names``
    (a scene built, ``samples`` samples rendered and written into ``out_dir``, after a
    warm-up scene and sample), run by ``workers`` processes at once. Returns seconds:
    ``instance`` (a scene) and ``image`` (a sample), each a mean over the jobs while they ran
    side by side, and ``worker``: the wall time beyond the slowest timed job (starting the
    worker processes and their warm-up)."""
    if not names or samples < 1:
        raise ValueError("time_rendering needs at least one object and one sample")
    out = Path(out_dir)
    args = [
        (name, out / f"job{k}", samples, config or RenderConfig()) for k, name in enumerate(names)
    ]
    started = time.perf_counter()
    timings = list(_map(_time_job, args, workers))
    wall = time.perf_counter() - started
    slowest = max(instance + samples * image for instance, image in timings)
    return {
        "worker": max(wall - slowest, 0.0),
        "instance": float(np.mean([instance for instance, _ in timings])),
        "image": float(np.mean([image for _, image in timings])),
    }


def _time_job(args: tuple[str, Path, int, RenderConfig]) -> tuple[float, float]:
    """Seconds to build one object's scene, and per sample rendered and written, after a
    warm-up scene and sample (a worker's first scene pays its one-off costs)."""
    name, out, samples, config = args
    for sub in ("images", "masks", "depth", "meta"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    instance = Instance(name, name, None)
    timings = []
    for first, count in ((0, 1), (1, samples)):  # warm-up, then timed
        started = time.perf_counter()
        scene = SceneRenderer(resolve_object(name), config)
        built = time.perf_counter()
        try:
            for k in range(first, first + count):
                _write_sample(scene, instance, out, 0, (f"{_slug(name)}_{k:05d}", k, "test"))
        finally:
            scene.close()
        timings.append((built - started, (time.perf_counter() - built) / count))
    return timings[-1]


__all__ = [
    "FORMAT", "FORMAT_VERSION", "OBJECT_GROUPS", "SPLITS", "SPLIT_RULES", "Instance",
    "RenderConfig", "SceneRenderer", "SplitData", "decode_depth", "encode_depth",
    "expand_objects", "load_depth", "load_manifest", "load_split", "plan_counts",
    "render_dataset", "sample_rng", "time_rendering",
]  # fmt: skip
