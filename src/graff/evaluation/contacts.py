"""Where a grasp touches the object: the share of the hand's contact force that lands on
the affordance region (contact map > 0.5).

The functionality metric's Chamfer rule (hand points within 6 cm of the affordance points)
passes a grasp beside the functional part, say a mug held by its rim next to the handle.
This measure looks at the contacts themselves: each hand-object contact touches one of the
object's convex collision pieces, and its normal force counts as on the region when that
piece is: when most of the piece's vertices lie nearest visual vertices of the region. A
built-in object's pieces each belong to one of its parts (a mug's handle, its wall); a
scan's pieces come from convex decomposition and may straddle the region's edge, so there
the measure is coarser.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from graff.objects.asset import AFFORDANCE_THRESHOLD, ObjectAsset

if TYPE_CHECKING:
    from graff.sim.grasp_env import GraspEnv

MOST_OF_THE_FORCE = 0.5
"""A grasp is functional by contact when more than this share of its force is on the region."""

_PIECES: dict[int, tuple[ObjectAsset, np.ndarray]] = {}
"""Per asset: the asset (kept alive, so its id stays its own) and its pieces' labels."""


def pieces_on_region(asset: ObjectAsset) -> np.ndarray:
    """Per collision piece of ``asset``: True when most of its vertices lie nearest a visual
    vertex of the affordance region (all False without a contact map)."""
    if id(asset) not in _PIECES:
        if not asset.has_contact_map:
            labels = np.zeros(len(asset.pieces), dtype=bool)
        else:
            tree = cKDTree(np.asarray(asset.visual.vertices, dtype=float))
            region = asset.affordance_mask
            labels = np.array(
                [
                    region[tree.query(np.asarray(piece.vertices, dtype=float))[1]].mean()
                    > AFFORDANCE_THRESHOLD
                    for piece in asset.pieces
                ]
            )
        _PIECES[id(asset)] = (asset, labels)
    return _PIECES[id(asset)][1]


def affordance_contact_share(asset: ObjectAsset, pieces: np.ndarray, forces: np.ndarray) -> float:
    """The share of the contact force ``forces`` (N), each on collision piece ``pieces``,
    that lands on the affordance region: 0 without contact force, NaN without a contact
    map (nothing to measure against)."""
    total = float(np.sum(forces))
    if not asset.has_contact_map:
        return float("nan")
    if len(pieces) == 0 or total <= 0:
        return 0.0
    return float(np.sum(forces[pieces_on_region(asset)[pieces]]) / total)


def grasp_contact_share(env: GraspEnv) -> float:
    """:func:`affordance_contact_share` of the env's current state."""
    pieces, forces = env.world.hand_contact_forces()
    return affordance_contact_share(env.asset, pieces, forces)
