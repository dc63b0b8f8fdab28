"""Import any triangle mesh (OBJ, STL, PLY, GLB) as a novel object without a contact map.

:func:`import_mesh` loads the file, puts it in its most probable stable pose on a table
(trimesh's quasi-static pose analysis on the convex hull), scales it so its longest extent is
``size`` metres, decomposes it into convex collision pieces with CoACD and moves it into the
rest pose (lowest point at z = 0, footprint centred). CoACD takes seconds on a detailed mesh,
so decompositions are cached by a hash of the mesh and the CoACD settings.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import logging
import os
import sys
from pathlib import Path

import coacd
import numpy as np
import trimesh
from scipy.spatial import QhullError

from graff.objects.asset import AssetError, ObjectAsset, check_mesh, load_mesh, rest_offset

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb")
DEFAULT_SIZE = 0.15
"""Longest extent (m) of an imported object, about a household object's size."""

COACD_THRESHOLD = 0.1
"""CoACD concavity threshold: coarse (its default is 0.05)."""
COACD_SETTINGS = {
    "max_convex_hull": 16,
    "resolution": 1000,
    "mcts_nodes": 10,
    "mcts_iterations": 60,
    "seed": 0,
}
"""Other CoACD settings: at most 16 pieces (MuJoCo geoms) and a coarser search than CoACD's
defaults (2000, 20, 150), for speed."""
MIN_PIECE_VOLUME = 1e-9
"""Convex pieces smaller than this (m^3, 1 mm^3) are dropped as slivers."""

ENV_CACHE = "GRAFF_CACHE"
"""Environment variable naming graff's cache folder (decompositions go to its ``coacd/``)."""


def default_cache_dir() -> Path:
    """``$GRAFF_CACHE/coacd``, else ``coacd/`` in the running environment's own cache folder
    (``<sys.prefix>/var/cache/graff``: inside the venv, nothing is cached outside it)."""
    base = os.environ.get(ENV_CACHE)
    return (Path(base) if base else Path(sys.prefix) / "var" / "cache" / "graff") / "coacd"


def import_mesh(
    path: str | Path,
    name: str | None = None,
    size: float = DEFAULT_SIZE,
    cache_dir: str | Path | None = None,
    threshold: float = COACD_THRESHOLD,
    stable_pose: bool = True,
) -> ObjectAsset:
    """Import a mesh file as a ``"novel"`` object (no contact map).

    Args:
        name: object name and category; defaults to the file's stem.
        size: longest extent after import, metres.
        cache_dir: where CoACD decompositions are cached (default :func:`default_cache_dir`).
        threshold: CoACD concavity threshold (smaller: more, tighter pieces, slower).
        stable_pose: rotate into the most probable resting pose; False keeps the file's
            orientation (z up).
    """
    path = Path(path)
    if not size > 0:
        raise ValueError(f"size must be positive, got {size}")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise AssetError(f"{path}: unsupported mesh format (expected one of {MESH_SUFFIXES})")
    mesh = _read(path)
    probability = 1.0
    if stable_pose:
        transform, probability = _most_stable_pose(mesh)
        mesh.apply_transform(transform)
    mesh.apply_scale(size / float(np.max(mesh.extents)))
    pieces, key = convex_decompose(mesh, str(path), threshold=threshold, cache_dir=cache_dir)
    offset = rest_offset(np.vstack([p.vertices for p in pieces]))
    mesh.apply_translation(offset)
    for piece in pieces:
        piece.apply_translation(offset)
    name = name or path.stem
    try:
        return ObjectAsset(
            name=name,
            category=name,
            split="novel",
            visual=mesh,
            pieces=pieces,
            contact=None,
            mass=1.0,
            source="mesh",
            metadata={
                "file": path.name,
                "watertight_input": bool(mesh.is_watertight),
                "stable_pose_probability": round(float(probability), 4),
                "coacd_threshold": threshold,
                "coacd_key": key,
            },
        )
    except AssetError as err:
        raise AssetError(f"{path}: {err}") from err


def convex_decompose(
    mesh: trimesh.Trimesh,
    what: str,
    threshold: float = COACD_THRESHOLD,
    cache_dir: str | Path | None = None,
) -> tuple[list[trimesh.Trimesh], str]:
    """Convex pieces of ``mesh`` by CoACD, cached; returns (pieces, cache key).

    ``what`` names the mesh in errors. The key is the sha256 of the vertices, faces and
    CoACD settings, so any change to the mesh or the settings recomputes.
    """
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    params = {"threshold": threshold, **COACD_SETTINGS}
    digest = hashlib.sha256(vertices.tobytes())
    digest.update(faces.tobytes())
    digest.update(json.dumps(params, sort_keys=True).encode())
    digest.update(importlib.metadata.version("coacd").encode())
    key = digest.hexdigest()
    cache_path = Path(cache_dir or default_cache_dir()) / f"{key}.npz"
    if cache_path.is_file():
        with np.load(cache_path) as data:
            hulls = [data[f"v{k}"] for k in range(len(data.files))]
        log.debug("CoACD cache hit %s for %s", cache_path, what)
    else:
        coacd.set_log_level("error")
        parts = coacd.run_coacd(coacd.Mesh(vertices, faces), **params)
        hulls = [np.asarray(part_vertices) for part_vertices, _ in parts]
        cache_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache_path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **{f"v{k}": v for k, v in enumerate(hulls)})
        tmp.replace(cache_path)
    pieces = []
    for hull_vertices in hulls:
        try:
            piece = convex_piece(hull_vertices)
        except QhullError:  # flat or fewer than 4 points: no solid
            continue
        if piece.is_watertight and piece.volume > MIN_PIECE_VOLUME:
            pieces.append(piece)
    if not pieces:
        state = "watertight" if mesh.is_watertight else "not watertight (open or non-manifold)"
        raise AssetError(
            f"{what}: convex decomposition (CoACD) produced no solid pieces; the mesh is {state}"
        )
    return pieces, key


def convex_piece(points: np.ndarray) -> trimesh.Trimesh:
    """Watertight convex hull of ``points`` (metres).

    Points are rounded to 1 um first: near-coincident points otherwise give sliver facets
    that trimesh drops, leaving a hole in the hull.
    """
    return trimesh.convex.convex_hull(np.round(np.asarray(points, dtype=np.float64), 6))


def _read(path: Path) -> trimesh.Trimesh:
    """The mesh in ``path``, duplicate vertices merged, with clear errors on bad content."""
    raw = load_mesh(path)
    check_mesh(raw, str(path), require_watertight=False)
    mesh = trimesh.Trimesh(raw.vertices, raw.faces, process=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    check_mesh(mesh, str(path), require_watertight=False)
    centred = np.asarray(mesh.vertices) - np.asarray(mesh.vertices).mean(axis=0)
    spread = np.linalg.svd(centred, compute_uv=False)
    if spread[-1] < 1e-4 * spread[0]:
        raise AssetError(f"{path}: mesh is degenerate (flat: all vertices lie in one plane)")
    if not mesh.is_watertight:
        log.warning("%s: mesh is not watertight; CoACD will remesh it to decompose it", path)
    return mesh


def _most_stable_pose(mesh: trimesh.Trimesh) -> tuple[np.ndarray, float]:
    """The most probable resting pose on a plane (4x4 transform) and its probability."""
    solid = mesh if mesh.is_volume else mesh.convex_hull
    transforms, probabilities = trimesh.poses.compute_stable_poses(
        mesh, center_mass=solid.center_mass
    )
    if len(transforms) == 0:
        return np.eye(4), 1.0
    best = int(np.argmax(probabilities))
    return transforms[best], float(probabilities[best])
