"""ContactDB objects: real scans with human use-intent contact maps, as ported for GRAFF.

A ContactDB folder (see its README) holds one sub-folder per object::

    <object>/object.json       scale, pieces (file + euler), contact_points, contact_map
    <object>/pieces/<k>.stl    convex collision pieces, raw (unscaled)
    <object>/contact_map.ply   scan with per-vertex grey level = contact strength (optional)

:func:`load_contactdb` turns one object into an :class:`~graff.objects.asset.ObjectAsset`:

* collision pieces: each STL is scaled, rotated by its ``euler`` (radians, MuJoCo's default
  ``eulerseq="xyz"``: intrinsic x, y', z'', i.e. ``R = Rx @ Ry @ Rz``) and replaced by its
  convex hull, so every piece is a watertight convex solid;
* visual mesh and contact: the scaled scan with contact = grey level in [0, 1] when the
  object has a ``contact_map.ply``. Otherwise (knife, pan, toothbrush) the visual mesh is the
  union of the pieces' surfaces (subdivided like built-in objects) and contact is derived from
  the ``contact_points``: 1 within :data:`CONTACT_FULL_RADIUS` of a contact point, falling
  smoothly to 0 at :data:`CONTACT_ZERO_RADIUS`, so the affordance region (contact > 0.5) is
  the surface within 1 cm of the points;
* rest pose: the data's pose has its lowest vertex at z ~ 0 but is not always a resting
  pose (the light bulb would tip 21 degrees, the toothpaste 4), so the pieces are settled
  onto the hull face they rest on, as built-ins are, then the lowest point is put at z = 0
  and the footprint centred; the same rigid transform moves the pieces, the visual mesh and
  the contact points.

The scans (7k-52k vertices) load in well under a second and compile in MuJoCo in ~0.2 s, so
they are kept at full resolution.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from trimesh.transformations import euler_matrix, translation_matrix

from graff.objects.asset import FRONT_YAW_RANGE_DEG, AssetError, ObjectAsset, load_mesh, rest_offset
from graff.objects.mesh_import import convex_piece
from graff.objects.parts import VISUAL_EDGE, Part
from graff.objects.shapes import settle

ENV_ROOT = "GRAFF_CONTACTDB"
"""Environment variable naming the ContactDB folder."""

MUJOCO_EULER_AXES = "rxyz"
"""MuJoCo's default ``eulerseq="xyz"`` in trimesh's notation: rotating (intrinsic) axes x, y, z."""

CONTACT_FULL_RADIUS = 0.005
"""Distance (m) from a contact point within which derived contact is 1."""
CONTACT_ZERO_RADIUS = 0.015
"""Distance (m) from the nearest contact point beyond which derived contact is 0.

Contact crosses 0.5 at 1 cm, a middle choice: on the nine scanned objects the region within
1 cm of the contact points has IoU 0.14-0.61 with the scanned affordance region (wider radii
suit the broadly held apple and door knob, narrower ones the cup's fingertip spots); the
contact points are only a rough proxy for the scanned maps."""

_REQUIRED_KEYS = ("scale", "pieces", "contact_points")


BACK_YAW_RANGE_DEG = (0.0, 180.0)
AUTHORS_YAW_RANGES_DEG: dict[str, tuple[float, float]] = {
    name: BACK_YAW_RANGE_DEG for name in ("cell_phone", "stapler", "teapot", "toothpaste")
}
"""The authors' "front semicircle" yaw ranges (their released env): 180-360 degrees for
every ContactDB object except these four, which use 0-180."""


def default_contactdb_root() -> Path | None:
    """The ContactDB folder: ``$GRAFF_CONTACTDB``, else ``../shared/contactdb`` from the
    working directory, else ``shared/contactdb`` next to the repository; None if none exists."""
    if os.environ.get(ENV_ROOT):
        return Path(os.environ[ENV_ROOT])
    repo_root = Path(__file__).resolve().parents[3]
    for candidate in (Path.cwd().parent / "shared", repo_root.parent / "shared"):
        if (candidate / "contactdb").is_dir():
            return candidate / "contactdb"
    return None


def contactdb_names(root: str | Path | None = None) -> list[str]:
    """Names of the objects in a ContactDB folder (sub-folders with an ``object.json``).

    With no ``root`` and no ContactDB found, returns an empty list.
    """
    folder = _resolve_root(root, required=False)
    if folder is None:
        return []
    return sorted(p.name for p in folder.iterdir() if (p / "object.json").is_file())


def load_contactdb(name: str, root: str | Path | None = None) -> ObjectAsset:
    """Load ContactDB object ``name`` as an asset named ``contactdb:<name>``, in rest pose."""
    source = _read(name, root)
    transform = _rest_transform(source.pieces)
    for piece in source.pieces:
        piece.apply_transform(transform)
    points = trimesh.transform_points(source.contact_points, transform)
    if source.scan_path is not None:
        visual, contact = _read_scan(source.scan_path, source.scale)
        visual.apply_transform(transform)
        contact_source = "scan"
    else:
        visual = _pieces_surface(source.pieces)
        contact = contact_from_points(np.asarray(visual.vertices), points)
        contact_source = "contact_points"
    try:
        return ObjectAsset(
            name=f"contactdb:{name}",
            category=name,
            split="seen",
            visual=visual,
            pieces=source.pieces,
            contact=contact,
            mass=1.0,
            source="contactdb",
            yaw_range_deg=AUTHORS_YAW_RANGES_DEG.get(name, FRONT_YAW_RANGE_DEG),
            metadata={
                "contactdb_name": name,
                "contactdb_scale": source.scale,
                "contact_source": contact_source,
                "contact_points": len(points),
                "rest_transform": np.round(transform, 9).tolist(),
            },
        )
    except AssetError as err:
        raise AssetError(f"{source.folder}: {err}") from err


def load_contact_points(name: str, root: str | Path | None = None) -> np.ndarray:
    """The object's representative contact points (N, 3), in the frame of its loaded asset."""
    source = _read(name, root)
    return trimesh.transform_points(source.contact_points, _rest_transform(source.pieces))


def contact_from_points(vertices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Contact strength per vertex from its distance to the nearest contact point.

    1 within :data:`CONTACT_FULL_RADIUS`, 0 beyond :data:`CONTACT_ZERO_RADIUS`, smoothstep
    in between.
    """
    distance, _ = cKDTree(points).query(vertices)
    t = np.clip(
        (CONTACT_ZERO_RADIUS - distance) / (CONTACT_ZERO_RADIUS - CONTACT_FULL_RADIUS), 0.0, 1.0
    )
    return t * t * (3.0 - 2.0 * t)


# ---------------------------------------------------------------------- helpers
@dataclass
class _Source:
    """One ContactDB object as read from disk (scaled and rotated, not yet in rest pose)."""

    folder: Path
    scale: float
    pieces: list[trimesh.Trimesh]
    contact_points: np.ndarray
    scan_path: Path | None


def _resolve_root(root: str | Path | None, required: bool) -> Path | None:
    folder = Path(root) if root is not None else default_contactdb_root()
    if folder is None:
        if required:
            raise AssetError(
                f"ContactDB not found: set ${ENV_ROOT} or pass its folder (e.g. --contactdb)"
            )
        return None
    if not folder.is_dir():
        raise AssetError(f"{folder}: no such ContactDB folder")
    return folder


def _read(name: str, root: str | Path | None) -> _Source:
    base = _resolve_root(root, required=True)
    assert base is not None  # required=True raises instead
    folder = base / name
    if not folder.is_dir():
        available = ", ".join(contactdb_names(base)) or "none"
        raise AssetError(f"{folder}: no such ContactDB object (available: {available})")
    meta_path = folder / "object.json"
    if not meta_path.is_file():
        raise AssetError(f"{meta_path}: missing")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise AssetError(f"{meta_path}: invalid JSON ({err})") from err
    missing = [key for key in _REQUIRED_KEYS if key not in meta]
    if missing:
        raise AssetError(f"{meta_path}: missing keys {missing}")
    scale = float(meta["scale"])
    if not (np.isfinite(scale) and scale > 0):
        raise AssetError(f"{meta_path}: scale must be positive, got {meta['scale']}")
    if not meta["pieces"]:
        raise AssetError(f"{meta_path}: lists no collision pieces")
    pieces = []
    for k, entry in enumerate(meta["pieces"]):
        try:
            rel = entry["file"]
            ai, aj, ak = (float(a) for a in entry.get("euler", (0, 0, 0)))
        except (KeyError, TypeError, ValueError) as err:
            raise AssetError(f"{meta_path}: piece {k} needs 'file' and 3 'euler' angles") from err
        raw = load_mesh(folder / rel)
        transform = euler_matrix(ai, aj, ak, axes=MUJOCO_EULER_AXES)
        vertices = trimesh.transform_points(np.asarray(raw.vertices) * scale, transform)
        pieces.append(convex_piece(vertices))
    points = np.asarray(meta["contact_points"], dtype=np.float64).reshape(-1, 3)
    if len(points) == 0 or not np.all(np.isfinite(points)):
        raise AssetError(f"{meta_path}: contact_points must be a non-empty list of finite xyz")
    scan = meta.get("contact_map")
    return _Source(folder, scale, pieces, points, folder / scan if scan else None)


def _read_scan(path: Path, scale: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """The scaled scan and its per-vertex contact (grey level of the vertex colour)."""
    mesh = load_mesh(path)
    vertex = mesh.metadata.get("_ply_raw", {}).get("vertex", {})
    data, properties = vertex.get("data"), vertex.get("properties", {})
    channels = ("red", "green", "blue")
    if data is None or any(c not in properties for c in channels):
        raise AssetError(f"{path}: contact map has no per-vertex colour (red, green, blue)")
    rgb = np.stack([np.asarray(data[c], dtype=np.float64).reshape(-1) for c in channels], axis=1)
    dtype = np.dtype(properties["red"])
    if np.issubdtype(dtype, np.integer):
        rgb /= np.iinfo(dtype).max
    contact = rgb.mean(axis=1)
    if not np.all(np.isfinite(contact)) or contact.min() < 0.0 or contact.max() > 1.0:
        raise AssetError(
            f"{path}: contact values must lie in [0, 1], got range "
            f"[{np.nanmin(contact):.3g}, {np.nanmax(contact):.3g}]"
        )
    visual = trimesh.Trimesh(np.asarray(mesh.vertices) * scale, mesh.faces, process=False)
    return visual, contact


def _rest_transform(pieces: list[trimesh.Trimesh]) -> np.ndarray:
    """4x4 transform from the data's pose to the rest pose.

    The object is settled onto the hull face it rests on from the data's pose (as built-ins
    are, :func:`graff.objects.shapes.settle`), then its lowest point is put at z = 0 and its
    footprint centred (:func:`graff.objects.asset.rest_offset`).
    """
    settled = settle([Part(f"piece_{k}", piece) for k, piece in enumerate(pieces)])
    rotation, _, _ = trimesh.registration.procrustes(
        pieces[0].vertices, settled[0].mesh.vertices, reflection=False, scale=False
    )
    vertices = np.vstack([p.mesh.vertices for p in settled])
    return translation_matrix(rest_offset(vertices)) @ rotation


def _pieces_surface(pieces: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """The pieces' surfaces as one mesh, subdivided to the contact-map resolution."""
    surfaces = []
    for piece in pieces:
        vertices, faces = trimesh.remesh.subdivide_to_size(
            piece.vertices, piece.faces, max_edge=VISUAL_EDGE, max_iter=12
        )
        surfaces.append(trimesh.Trimesh(vertices, faces, process=False))
    return cast(trimesh.Trimesh, trimesh.util.concatenate(surfaces))  # Trimeshes in, one out
