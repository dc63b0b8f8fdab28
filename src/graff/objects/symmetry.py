"""How much an object's look says about where its contact map lies, turned about the vertical.

An episode (and a Stage I view) turns the object about the vertical axis, to a yaw in the
object's own range. When the shape is symmetric about that axis (a cup without a handle,
a light bulb) every turn looks the same, yet a one-sided contact map turns with it: no
image can say on which side the region is. :func:`yaw_symmetry_error` measures how far a
shape is from such symmetry over its yaw range; :func:`yaw_blind_iou` is the best IoU,
over the surface, of a map that does not depend on the turn (the contact map averaged over
the range, thresholded at its best level): where the shape is symmetric, about what any
predictor that sees only the shape can reach. Both are measured on the whole surface, not
on the part a camera sees.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from graff.objects.asset import ObjectAsset, vertex_areas

TURNS = 12
"""Turns about the vertical (evenly spaced over the yaw range) that the measures average."""


def turned_vertices(
    asset: ObjectAsset, turns: int = TURNS, yaw_range_deg: tuple[float, float] | None = None
) -> np.ndarray:
    """The visual vertices (V, 3) turned about the vertical axis through the middle of
    their footprint by ``turns`` angles spread evenly over the yaw range's width (the
    asset's own range by default), the first by 0: (turns, V, 3)."""
    if turns < 1:
        raise ValueError(f"turns must be >= 1, got {turns}")
    low, high = yaw_range_deg or asset.yaw_range_deg
    vertices = np.asarray(asset.visual.vertices, dtype=float)
    centre = (vertices[:, :2].min(axis=0) + vertices[:, :2].max(axis=0)) / 2.0
    width = np.radians(high - low)
    full_turn = np.isclose(width, 2.0 * np.pi)
    angles = np.linspace(0.0, width, turns, endpoint=not full_turn)
    cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]
    x, y = vertices[:, 0] - centre[0], vertices[:, 1] - centre[1]
    turned = np.empty((turns, *vertices.shape))
    turned[..., 0] = centre[0] + cos * x - sin * y
    turned[..., 1] = centre[1] + sin * x + cos * y
    turned[..., 2] = vertices[:, 2]
    return turned


def nearest_after_turns(
    asset: ObjectAsset, turns: int = TURNS, yaw_range_deg: tuple[float, float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """For each turn and turned vertex, the distance (m) to the nearest original vertex and
    that vertex's index: two (turns, V) arrays, from one k-d tree."""
    tree = cKDTree(np.asarray(asset.visual.vertices))
    distances, indices = tree.query(turned_vertices(asset, turns, yaw_range_deg))
    return distances, indices


def yaw_symmetry_error(
    asset: ObjectAsset,
    turns: int = TURNS,
    yaw_range_deg: tuple[float, float] | None = None,
    nearest: tuple[np.ndarray, np.ndarray] | None = None,
) -> float:
    """Area-weighted mean distance (m) from the turned surface to the nearest original
    vertex, averaged over the turns: near the mesh's vertex spacing for a shape symmetric
    about the vertical, centimetres for a mug's handle or a hammer. ``nearest``: a
    :func:`nearest_after_turns` result to reuse."""
    distances, _ = nearest or nearest_after_turns(asset, turns, yaw_range_deg)
    return float(np.mean(np.average(distances, axis=1, weights=vertex_areas(asset.visual))))


def yaw_blind_iou(
    asset: ObjectAsset,
    turns: int = TURNS,
    yaw_range_deg: tuple[float, float] | None = None,
    nearest: tuple[np.ndarray, np.ndarray] | None = None,
) -> float:
    """The best area-weighted IoU with the affordance region (contact > 0.5) of the
    contact map averaged over ``turns`` turns across the yaw range, thresholded at the best
    of its levels. ``nearest``: a :func:`nearest_after_turns` result to reuse.

    Raises ValueError for an object without a contact map or with an empty region."""
    if asset.contact is None:
        raise ValueError(f"{asset.name}: no contact map")
    truth = asset.affordance_mask
    if not truth.any():
        raise ValueError(f"{asset.name}: the affordance region (contact > 0.5) is empty")
    _, indices = nearest or nearest_after_turns(asset, turns, yaw_range_deg)
    averaged = np.asarray(asset.contact, dtype=float)[indices].mean(axis=0)
    return best_threshold_iou(averaged, truth, vertex_areas(asset.visual))


def best_threshold_iou(scores: np.ndarray, truth: np.ndarray, weights: np.ndarray) -> float:
    """The best weighted IoU with ``truth`` of ``scores >= level`` over every level."""
    order = np.argsort(-scores, kind="stable")
    ranked, hit, weight = scores[order], truth[order], weights[order]
    intersection = np.cumsum(weight * hit)
    union = weight[truth[order]].sum() + np.cumsum(weight * ~hit)
    # Only whole groups of tied scores can be taken: the last index of each group.
    ends = np.flatnonzero(np.append(ranked[1:] != ranked[:-1], True))
    return float(np.max(intersection[ends] / union[ends]))


def symmetry_row(asset: ObjectAsset, turns: int = TURNS) -> dict:
    """One object's yaw range, :func:`yaw_symmetry_error` (cm) and :func:`yaw_blind_iou`
    (None without an affordance region), from one nearest-vertex search."""
    nearest = nearest_after_turns(asset, turns)
    try:
        blind: float | None = round(yaw_blind_iou(asset, nearest=nearest), 3)
    except ValueError:  # no contact map, or an empty region
        blind = None
    return {
        "yaw_range_deg": list(asset.yaw_range_deg),
        "yaw_symmetry_error_cm": round(100 * yaw_symmetry_error(asset, nearest=nearest), 2),
        "yaw_blind_iou": blind,
    }
