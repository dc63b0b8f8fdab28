"""Compose objects from convex parts.

A procedural object is a list of :class:`Part`: each is one convex solid (it becomes one
MuJoCo collision geom) tagged with a part name and whether it is the functional part
(handle, grip, body) people hold. :func:`assemble` turns parts into an
:class:`~graff.objects.asset.ObjectAsset`: the visual mesh is the parts' surfaces, finely
subdivided so contact maps have resolution; collision pieces are the convex parts; the
object is put in its rest pose (lowest point at z = 0, footprint centred).
Concave shapes (a mug's interior, a pan's dish) are built from several convex parts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import cast

import numpy as np
import numpy.typing as npt
import trimesh
from trimesh.transformations import rotation_matrix, translation_matrix

from graff.objects.asset import (
    FRONT_XY,
    FRONT_YAW_RANGE_DEG,
    AssetError,
    ObjectAsset,
    Split,
    affordance_direction,
    rest_offset,
)

VISUAL_EDGE = 0.006
"""Longest visual-mesh edge (m): sets the contact map's resolution."""


@dataclass
class Part:
    """One convex solid of an object."""

    name: str
    mesh: trimesh.Trimesh
    functional: bool = False

    def moved(self, transform: np.ndarray) -> Part:
        """A copy transformed by a 4x4 matrix."""
        mesh = self.mesh.copy()
        mesh.apply_transform(transform)
        return Part(self.name, mesh, self.functional)


# ------------------------------------------------------------------ primitives
def box(size: Sequence[float]) -> trimesh.Trimesh:
    """Axis-aligned box of full extents ``size`` centred at the origin."""
    return trimesh.creation.box(extents=np.asarray(size, dtype=float))


def cylinder(radius: float, height: float, sections: int = 24) -> trimesh.Trimesh:
    """Cylinder along z centred at the origin."""
    return trimesh.creation.cylinder(radius=radius, height=height, sections=sections)


def capsule(radius: float, length: float) -> trimesh.Trimesh:
    """Capsule along z centred at the origin; ``length`` is the straight segment."""
    return trimesh.creation.capsule(height=length, radius=radius, count=[16, 16])


def hull(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of a point set."""
    return trimesh.convex.convex_hull(np.asarray(points, dtype=float))


def place(
    mesh: trimesh.Trimesh,
    position: npt.ArrayLike = (0.0, 0.0, 0.0),
    axis: Sequence[float] | None = None,
    angle: float = 0.0,
) -> trimesh.Trimesh:
    """A copy of ``mesh`` rotated by ``angle`` (rad) about ``axis`` then moved to ``position``."""
    mesh = mesh.copy()
    if axis is not None and angle != 0.0:
        mesh.apply_transform(rotation_matrix(angle, axis))
    mesh.apply_transform(translation_matrix(position))
    return mesh


# ------------------------------------------------------------------- assembly
def assemble(
    name: str,
    category: str,
    split: Split,
    parts: Sequence[Part],
    contact: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    mass: float = 1.0,
    metadata: dict | None = None,
) -> ObjectAsset:
    """Build an asset from convex parts, in rest pose.

    Args:
        contact: maps (visual vertices (V, 3), functional mask (V,)) to contact strength
            (V,) in [0, 1]; None for an object without a contact map.
    """
    if not parts:
        raise AssetError(f"object {name!r}: no parts")
    pieces = [trimesh.convex.convex_hull(p.mesh.vertices) for p in parts]
    visuals, functional = [], []
    for part, piece in zip(parts, pieces, strict=True):
        vertices, faces = trimesh.remesh.subdivide_to_size(
            piece.vertices, piece.faces, max_edge=VISUAL_EDGE, max_iter=12
        )
        visuals.append(trimesh.Trimesh(vertices, faces, process=False))
        functional.append(np.full(len(vertices), part.functional))
    visual = cast(trimesh.Trimesh, trimesh.util.concatenate(visuals))  # Trimeshes in, one out
    functional_mask = np.concatenate(functional)

    offset = rest_offset(np.vstack([p.vertices for p in pieces]))
    visual.apply_translation(offset)
    for piece in pieces:
        piece.apply_translation(offset)
    values = None
    if contact is not None:
        values = np.clip(contact(np.asarray(visual.vertices), functional_mask), 0.0, 1.0)
    meta = {"parts": [p.name for p in parts], **(metadata or {})}
    return ObjectAsset(
        name=name,
        category=category,
        split=split,
        visual=visual,
        pieces=pieces,
        contact=values,
        functional=functional_mask,
        mass=mass,
        source="builtin",
        metadata=meta,
    )


def turn_to_front(asset: ObjectAsset) -> ObjectAsset:
    """The asset turned about the vertical so that its affordance region's centroid lies
    along +x (:data:`~graff.objects.asset.FRONT_XY`), footprint recentred; unchanged when
    the region has no direction.

    With the front along +x, the yaw range :data:`~graff.objects.asset.FRONT_YAW_RANGE_DEG`
    turns the functional part towards the hand at every yaw.
    """
    direction = affordance_direction(asset)
    if direction is None:
        return replace(asset, yaw_range_deg=FRONT_YAW_RANGE_DEG)
    angle = float(np.arctan2(FRONT_XY[1], FRONT_XY[0]) - np.arctan2(direction[1], direction[0]))
    turn = rotation_matrix(angle, [0.0, 0.0, 1.0])
    visual = asset.visual.copy()
    pieces = [piece.copy() for piece in asset.pieces]
    for mesh in (visual, *pieces):
        mesh.apply_transform(turn)
    shift = rest_offset(np.vstack([p.vertices for p in pieces]))
    for mesh in (visual, *pieces):
        mesh.apply_translation(shift)
    metadata = {**asset.metadata, "turned_deg": round(float(np.degrees(angle)), 3)}
    return replace(
        asset, visual=visual, pieces=pieces, metadata=metadata, yaw_range_deg=FRONT_YAW_RANGE_DEG
    )
