"""The object asset: one format for built-in, ContactDB and imported objects.

An :class:`ObjectAsset` holds everything the simulator and the affordance model need:
a visual mesh with a per-vertex contact map (human contact strength in [0, 1]), convex
collision pieces, the affordance region (visual vertices with contact > 0.5, the paper's
threshold), physical defaults, and provenance. Geometry is in metres, in the object frame,
already in its stable upright rest pose: the lowest point is at z = 0 and the footprint is
centred on the z axis.

On disk an asset is a folder::

    object.json        metadata (name, category, split, source, mass, scale, pieces, ...)
    visual.ply         visual mesh (vertices are float32-exact, so the round trip is lossless)
    contact.npy        per-vertex contact strength of visual.ply, float64 in [0, 1]
    functional.npy     per-vertex bool, True on the functional part (optional)
    pieces/<k>.ply     convex collision pieces
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, cast

import numpy as np
import trimesh

AFFORDANCE_THRESHOLD = 0.5
"""Contact strength above which a vertex belongs to the affordance region (GRAFF, Sec. III-A)."""

FORMAT_VERSION = 1

DEFAULT_YAW_RANGE_DEG = (0.0, 180.0)
"""Yaw range of an object that says nothing of which side faces the hand (imported meshes)."""
HAND_SIDE_XY = (0.0, -1.0)
"""Unit direction in the scene's xy plane from the object towards the hand: the scene's
convention, which yaw ranges that turn a functional part to the hand refer to."""
FRONT_XY = (1.0, 0.0)
"""Object-frame direction of a built-in object's functional part ("front")."""
FRONT_YAW_RANGE_DEG = (180.0, 360.0)
"""Yaws that turn :data:`FRONT_XY` towards the hand's side (yaw 270 points it at the hand);
the authors' range for most ContactDB objects."""

Split = Literal["seen", "novel"]
SPLITS: tuple[str, ...] = ("seen", "novel")
TILT_AXES: dict[str, tuple[float, float, float]] = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0)}
"""Object-frame axes a variant's geometry may be tipped about (:meth:`ObjectAsset.variant`)."""


class AssetError(ValueError):
    """An object asset, or the file it came from, is invalid."""


@dataclass(eq=False)
class ObjectAsset:
    """A graspable object with its human contact map.

    Attributes:
        name: unique name, e.g. ``"mug"`` or ``"mug-3"``.
        category: object category, e.g. ``"mug"``.
        split: ``"seen"`` (training categories) or ``"novel"`` (held-out categories).
        visual: visual mesh in the rest pose (metres, object frame).
        pieces: convex collision pieces in the same frame.
        contact: per-vertex contact strength of ``visual`` in [0, 1], or None when the
            object has no contact map (an imported mesh).
        functional: per-vertex bool mask of the functional part (handle, grip), if known.
        mass: default mass in kg (the paper's m0 is 1 kg).
        scale: default uniform scale applied in simulation.
        source: where it came from: ``"builtin"``, ``"contactdb"``, ``"mesh"``, ...
        metadata: free-form JSON-serialisable provenance (generator seed, file hash, ...).
        yaw_range_deg: (low, high) yaws in degrees about the vertical that an episode
            starts from; chosen so that the functional part faces the hand
            (:data:`HAND_SIDE_XY`) where the object has one.
    """

    name: str
    category: str
    split: Split
    visual: trimesh.Trimesh
    pieces: list[trimesh.Trimesh]
    contact: np.ndarray | None = None
    functional: np.ndarray | None = None
    mass: float = 1.0
    scale: float = 1.0
    source: str = "builtin"
    metadata: dict = field(default_factory=dict)
    yaw_range_deg: tuple[float, float] = DEFAULT_YAW_RANGE_DEG

    def __post_init__(self) -> None:
        self.yaw_range_deg = (float(self.yaw_range_deg[0]), float(self.yaw_range_deg[1]))
        # Vertices are kept float32-representable, the precision of PLY files, so that
        # save -> load is bit-exact (1e-8 m is far below any physical tolerance).
        self.visual = _float32_exact(self.visual)
        self.pieces = [_float32_exact(p) for p in self.pieces]
        self.validate()

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        """Raise :class:`AssetError` on bad content (the loader adds the folder name)."""
        where = f"object {self.name!r}"
        if self.split not in SPLITS:
            raise AssetError(f"{where}: split must be one of {SPLITS}, got {self.split!r}")
        check_mesh(self.visual, f"{where} visual mesh", require_watertight=False)
        if not self.pieces:
            raise AssetError(f"{where}: has no collision pieces")
        for k, piece in enumerate(self.pieces):
            check_mesh(piece, f"{where} collision piece {k}", require_watertight=True)
        n = len(self.visual.vertices)
        if self.contact is not None:
            contact = np.asarray(self.contact, dtype=np.float64)
            if contact.shape != (n,):
                raise AssetError(
                    f"{where}: contact map has shape {contact.shape}, expected ({n},) "
                    "(one value per visual vertex)"
                )
            if not np.all(np.isfinite(contact)) or contact.min() < 0.0 or contact.max() > 1.0:
                raise AssetError(
                    f"{where}: contact values must lie in [0, 1], got range "
                    f"[{np.nanmin(contact):.3g}, {np.nanmax(contact):.3g}]"
                )
            self.contact = contact
        if self.functional is not None:
            functional = np.asarray(self.functional, dtype=bool)
            if functional.shape != (n,):
                raise AssetError(
                    f"{where}: functional mask has shape {functional.shape}, expected ({n},)"
                )
            self.functional = functional
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise AssetError(f"{where}: mass must be a positive number of kg, got {self.mass}")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise AssetError(f"{where}: scale must be positive, got {self.scale}")
        try:
            check_yaw_range(self.yaw_range_deg)
        except AssetError as err:
            raise AssetError(f"{where}: {err}") from None

    # ------------------------------------------------------------- affordance
    @property
    def has_contact_map(self) -> bool:
        return self.contact is not None

    @property
    def affordance_mask(self) -> np.ndarray:
        """Per-vertex bool: contact > 0.5. All False when there is no contact map."""
        if self.contact is None:
            return np.zeros(len(self.visual.vertices), dtype=bool)
        return self.contact > AFFORDANCE_THRESHOLD

    @property
    def affordance_points(self) -> np.ndarray:
        """Visual vertices in the affordance region, (K, 3) metres, object frame."""
        return np.asarray(self.visual.vertices)[self.affordance_mask]

    @property
    def affordance_faces(self) -> np.ndarray:
        """Indices of visual faces whose three vertices all lie in the affordance region."""
        mask = self.affordance_mask
        return np.flatnonzero(mask[np.asarray(self.visual.faces)].all(axis=1))

    # -------------------------------------------------------------- geometry
    @property
    def extents(self) -> np.ndarray:
        """Axis-aligned size of the visual mesh, metres (before ``scale``)."""
        return np.asarray(self.visual.extents)

    @property
    def rest_extents(self) -> np.ndarray:
        """Size of the object at rest, longest first, metres (before ``scale``): its
        footprint's smallest enclosing rectangle and its height, whatever its yaw."""
        return rest_extents(np.asarray(self.visual.vertices))

    @property
    def coverage(self) -> float:
        """Share of the surface area in the affordance region (contact > 0.5); 0 without
        a contact map. Each vertex carries a third of its faces' area."""
        return contact_coverage(self.visual, self.contact)

    def summary(self) -> dict:
        """A JSON-friendly one-row description (used by ``graff objects list``)."""
        return {
            "name": self.name,
            "category": self.category,
            "split": self.split,
            "source": self.source,
            "pieces": len(self.pieces),
            "affordance_points": int(self.affordance_mask.sum()),
            "vertices": len(self.visual.vertices),
            "mass": self.mass,
            "scale": self.scale,
            "extents_m": [round(float(e), 4) for e in self.extents],
            "rest_extents_cm": [round(100 * float(e), 1) for e in self.rest_extents],
            "coverage": round(self.coverage, 3),
            "yaw_range_deg": list(self.yaw_range_deg),
        }

    def variant(
        self, name: str, scale: float | None = None, tilt_deg: float = 0.0, tilt_axis: str = "x"
    ) -> ObjectAsset:
        """A copy named ``name``: another simulated ``scale``, and/or the geometry tipped by
        ``tilt_deg`` about the object's ``tilt_axis`` (``x`` or ``y``; 90 about the axis
        across a lying object's length stands it on its end), then put back at rest (lowest
        point at z = 0, footprint centred). The contact map and the functional mask follow
        their vertices. Whether the new pose rests stably on the table is for the simulation
        to show: the rest pose is kept, not searched for."""
        if scale is not None and not scale > 0:
            raise AssetError(f"object {self.name!r}: scale must be positive, got {scale}")
        if not np.isfinite(tilt_deg):
            raise AssetError(f"object {self.name!r}: tilt must be finite, got {tilt_deg}")
        if tilt_axis not in TILT_AXES:
            allowed = ", ".join(TILT_AXES)
            raise AssetError(f"object {self.name!r}: tilt axis must be one of {allowed}")
        transform = trimesh.transformations.rotation_matrix(
            np.radians(tilt_deg), TILT_AXES[tilt_axis]
        )
        visual = self.visual.copy()
        visual.apply_transform(transform)
        pieces = [piece.copy() for piece in self.pieces]
        for piece in pieces:
            piece.apply_transform(transform)
        offset = rest_offset(np.vstack([piece.vertices for piece in pieces]))
        for mesh in (visual, *pieces):
            mesh.apply_translation(offset)
        metadata = {
            **self.metadata,
            "variant_of": self.name,
            "tilt_deg": float(tilt_deg),
            "tilt_axis": tilt_axis,
        }
        return ObjectAsset(
            name=name, category=self.category, split=self.split, visual=visual, pieces=pieces,
            contact=self.contact, functional=self.functional, mass=self.mass,
            scale=self.scale if scale is None else float(scale), source=self.source,
            metadata=metadata, yaw_range_deg=self.yaw_range_deg,
        )  # fmt: skip

    # ------------------------------------------------------------------ I/O
    def save(self, folder: str | Path) -> Path:
        """Write the asset to ``folder`` (created; existing asset files are replaced)."""
        folder = Path(folder)
        (folder / "pieces").mkdir(parents=True, exist_ok=True)
        for old in (folder / "pieces").glob("*.ply"):
            old.unlink()
        _export_ply(self.visual, folder / "visual.ply")
        for k, piece in enumerate(self.pieces):
            _export_ply(piece, folder / "pieces" / f"{k}.ply")
        for fname, array in (("contact.npy", self.contact), ("functional.npy", self.functional)):
            path = folder / fname
            if array is None:
                path.unlink(missing_ok=True)
            else:
                np.save(path, array)
        meta = {
            "format_version": FORMAT_VERSION,
            "name": self.name,
            "category": self.category,
            "split": self.split,
            "source": self.source,
            "mass": self.mass,
            "scale": self.scale,
            "yaw_range_deg": list(self.yaw_range_deg),
            "pieces": [f"pieces/{k}.ply" for k in range(len(self.pieces))],
            "contact_map": "contact.npy" if self.contact is not None else None,
            "functional": "functional.npy" if self.functional is not None else None,
            "metadata": self.metadata,
        }
        tmp = folder / "object.json.tmp"
        tmp.write_text(json.dumps(meta, indent=2))
        tmp.replace(folder / "object.json")
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> ObjectAsset:
        """Load an asset folder written by :meth:`save`."""
        folder = Path(folder)
        meta_path = folder / "object.json"
        if not folder.is_dir():
            raise AssetError(f"{folder}: no such object folder")
        if not meta_path.is_file():
            raise AssetError(f"{meta_path}: missing (not an exported graff object folder)")
        try:
            meta = json.loads(meta_path.read_text())
        except json.JSONDecodeError as err:
            raise AssetError(f"{meta_path}: invalid JSON ({err})") from err
        missing = {"name", "category", "split", "pieces"} - set(meta)
        if missing:
            raise AssetError(f"{meta_path}: missing keys {sorted(missing)}")
        visual = load_mesh(folder / "visual.ply")
        pieces = [load_mesh(folder / rel) for rel in meta["pieces"]]
        contact = _load_array(folder, meta.get("contact_map"))
        functional = _load_array(folder, meta.get("functional"))
        try:
            return cls(
                name=meta["name"],
                category=meta["category"],
                split=meta["split"],
                visual=visual,
                pieces=pieces,
                contact=contact,
                functional=functional,
                mass=float(meta.get("mass", 1.0)),
                scale=float(meta.get("scale", 1.0)),
                source=meta.get("source", "exported"),
                metadata=meta.get("metadata", {}),
                yaw_range_deg=tuple(meta.get("yaw_range_deg", DEFAULT_YAW_RANGE_DEG)),
            )
        except AssetError as err:
            raise AssetError(f"{folder}: {err}") from err


# ---------------------------------------------------------------------- helpers
def rest_offset(vertices: np.ndarray) -> np.ndarray:
    """Translation that puts the lowest point at z = 0 and centres the xy bounding box."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre = (lo + hi) / 2
    return np.array([-centre[0], -centre[1], -lo[2]])


def rest_extents(vertices: np.ndarray) -> np.ndarray:
    """Extents (3,) of points resting on z, longest first: the smallest rectangle around
    their xy footprint and their height."""
    vertices = np.asarray(vertices, dtype=float)
    _, rectangle = trimesh.bounds.oriented_bounds_2D(vertices[:, :2])
    return np.sort(np.append(rectangle, np.ptp(vertices[:, 2])))[::-1]


def vertex_areas(mesh: trimesh.Trimesh) -> np.ndarray:
    """Each vertex's share of ``mesh``'s surface: a third of its faces' area."""
    area = np.zeros(len(mesh.vertices))
    np.add.at(area, np.asarray(mesh.faces).ravel(), np.repeat(mesh.area_faces / 3, 3))
    return area


def contact_coverage(mesh: trimesh.Trimesh, contact: np.ndarray | None) -> float:
    """Share of ``mesh``'s surface area whose per-vertex ``contact`` exceeds 0.5 (0 if None)."""
    if contact is None:
        return 0.0
    area = vertex_areas(mesh)
    return float(area[np.asarray(contact) > AFFORDANCE_THRESHOLD].sum() / area.sum())


def check_yaw_range(yaw_range: tuple[float, float] | list[float]) -> None:
    """Raise :class:`AssetError` unless ``yaw_range`` is (low, high) in [0, 360], low < high."""
    values = tuple(yaw_range)
    if len(values) != 2 or not all(np.isfinite(v) for v in values):
        raise AssetError(f"yaw range must be two finite numbers (low, high), got {values!r}")
    lo, hi = values
    if not (0.0 <= lo < hi <= 360.0):
        raise AssetError(
            f"yaw range must satisfy 0 <= low < high <= 360 degrees, got ({lo:g}, {hi:g})"
        )


def affordance_offset(asset: ObjectAsset) -> np.ndarray | None:
    """The xy vector (m, object frame) from the object's centre of mass to its affordance
    region's centroid: the lever arm of a grasp on the region; None without a contact map."""
    points = asset.affordance_points
    if len(points) == 0:
        return None
    volumes = np.array([piece.volume for piece in asset.pieces])
    centres = np.array([piece.center_mass for piece in asset.pieces])
    com = (volumes[:, None] * centres).sum(axis=0) / volumes.sum()
    return points[:, :2].mean(axis=0) - com[:2]


def affordance_direction(asset: ObjectAsset) -> np.ndarray | None:
    """Unit xy direction of :func:`affordance_offset`, or None without a contact map or with
    a region centred on the centre of mass."""
    offset = affordance_offset(asset)
    if offset is None:
        return None
    norm = float(np.linalg.norm(offset))
    return offset / norm if norm > 1e-4 else None


def faces_hand(asset: ObjectAsset, yaw_deg: float) -> float:
    """Cosine of the angle between the affordance direction at ``yaw_deg`` and the hand's
    side (:data:`HAND_SIDE_XY`): above 0 when the functional part faces the hand; 1 without
    a direction."""
    direction = affordance_direction(asset)
    if direction is None:
        return 1.0
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    turned = np.array([c * direction[0] - s * direction[1], s * direction[0] + c * direction[1]])
    return float(turned @ np.asarray(HAND_SIDE_XY))


def check_mesh(mesh: trimesh.Trimesh, what: str, require_watertight: bool) -> None:
    """Raise :class:`AssetError` if ``mesh`` has no faces, non-finite or degenerate geometry."""
    if not isinstance(mesh, trimesh.Trimesh):
        raise AssetError(f"{what}: expected a triangle mesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise AssetError(f"{what}: mesh has no faces (or fewer than 4 vertices)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise AssetError(f"{what}: mesh has non-finite vertex coordinates")
    extents = np.asarray(mesh.extents)
    if np.min(extents) < 1e-5:
        raise AssetError(f"{what}: mesh is degenerate (flat: extents {extents.round(6)} m)")
    if require_watertight:
        if not mesh.is_watertight:
            raise AssetError(f"{what}: collision piece is not watertight")
        if mesh.volume <= 1e-12:
            raise AssetError(f"{what}: collision piece has no volume")
        if not is_convex_piece(mesh):
            raise AssetError(
                f"{what}: collision piece is not convex (MuJoCo would collide with its hull)"
            )


def is_convex_piece(mesh: trimesh.Trimesh, rtol: float = 1e-4) -> bool:
    """True when a closed mesh fills its convex hull (up to ``rtol`` of the volume).

    Tolerant of the float32 rounding of vertices, unlike ``trimesh``'s exact face test.
    """
    hull = mesh.convex_hull.volume
    return bool(hull > 0 and abs(hull - mesh.volume) <= rtol * hull)


def load_mesh(path: str | Path) -> trimesh.Trimesh:
    """Load one triangle mesh from ``path`` with a clear error on failure."""
    path = Path(path)
    if not path.is_file():
        raise AssetError(f"{path}: mesh file not found")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as err:  # trimesh raises many types for corrupt files
        raise AssetError(f"{path}: cannot be read as a mesh ({err})") from err
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise AssetError(f"{path}: mesh has no faces")
    return mesh


def _float32_exact(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The same mesh with vertices rounded to float32 (a no-op when they already are)."""
    if not isinstance(mesh, trimesh.Trimesh):
        return mesh  # rejected with a clear message by validate()
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    rounded = vertices.astype(np.float32).astype(np.float64)
    if np.array_equal(vertices, rounded, equal_nan=True):
        return mesh
    return trimesh.Trimesh(vertices=rounded, faces=np.asarray(mesh.faces), process=False)


def _export_ply(mesh: trimesh.Trimesh, path: Path) -> None:
    plain = trimesh.Trimesh(vertices=mesh.vertices, faces=np.asarray(mesh.faces), process=False)
    path.write_bytes(cast(bytes, plain.export(file_type="ply", encoding="binary")))


def _load_array(folder: Path, rel: str | None) -> np.ndarray | None:
    if rel is None:
        return None
    path = folder / rel
    if not path.is_file():
        raise AssetError(f"{path}: listed in object.json but missing")
    return np.load(path)
