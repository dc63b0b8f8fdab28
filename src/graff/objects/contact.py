"""Simulated human use-grasp contact maps and the paper's representative-map selection.

ContactDB records, for each object, thermal contact maps of about 50 participants grasping
it to use it; GRAFF reduces them to one map per object by k-medoids
clustering. For the built-in objects we simulate the participants: each leaves a few
Gaussian contact blobs on the functional part (the handle, grip or body people hold),
bleeding weakly onto neighbouring surfaces, and now and then a spill-over blob on another
part. :func:`representative_contact` then selects one participant's map as the paper does.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import kmedoids
import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from graff.objects.asset import AFFORDANCE_THRESHOLD

ContactFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class GraspStyle:
    """How simulated participants hold a category to use it (see :func:`simulate_participants`).

    Attributes:
        radius: (low, high) radius (m) of one contact blob: fingertip pads at the low end,
            a whole-hand wrap (an apple, a bulb) at several times that.
        bleed: factor on contact off the functional part; 1 lets a wrap spill onto the
            parts next to it as people's hands do (a door knob's neck, a knife's bolster).
    """

    radius: tuple[float, float] = (0.01, 0.03)
    bleed: float = 0.4

    @classmethod
    def hand(cls, size: float, bleed: float = 0.4) -> GraspStyle:
        """Blobs ``size`` times the fingertip default (1-3 cm), spilling by ``bleed``."""
        return cls(radius=(0.01 * size, 0.03 * size), bleed=bleed)


def simulate_participants(
    vertices: np.ndarray,
    functional_mask: np.ndarray,
    rng: np.random.Generator,
    n_participants: int = 50,
    blobs: tuple[int, int] = (1, 4),
    radius: tuple[float, float] = (0.01, 0.03),
    strength: tuple[float, float] = (0.75, 1.0),
    spill_probability: float = 0.1,
    spill_radius: tuple[float, float] = (0.008, 0.015),
    spill_reach: float = 0.04,
    bleed: float = 0.4,
) -> np.ndarray:
    """Contact maps (P, V) in [0, 1] of ``n_participants`` simulated use grasps.

    Each participant leaves ``blobs`` (inclusive range) contact blobs centred on points of
    the functional part, spread uniformly over its surface. A blob of radius r and
    strength s gives ``s * 2 ** -(d / r) ** 2`` at distance d (half strength at d = r),
    with r uniform in ``radius``; on non-functional vertices it is scaled by ``bleed``
    (fingers brushing the mug body next to its handle). With ``spill_probability`` a
    participant also leaves one smaller blob (radius in ``spill_radius``) centred on another
    part within ``spill_reach`` of the functional part. A map is the maximum over its blobs.
    When the mask is empty, the whole object counts as functional.
    """
    vertices = np.asarray(vertices, dtype=float)
    functional = np.asarray(functional_mask, dtype=bool)
    if not functional.any():
        functional = np.ones(len(vertices), dtype=bool)
    centres = _uniform_surface_points(vertices, np.flatnonzero(functional))
    others = np.flatnonzero(~functional)
    if len(others):
        gap, _ = cKDTree(vertices[functional]).query(vertices[others])
        near = others[gap <= spill_reach]
        others = near if len(near) else others
    attenuation = np.where(functional, 1.0, bleed)
    maps = np.zeros((n_participants, len(vertices)))
    for p in range(n_participants):
        count = rng.integers(blobs[0], blobs[1] + 1)
        for centre in rng.choice(centres, size=count):
            maps[p] = np.maximum(
                maps[p], attenuation * _blob(vertices, vertices[centre], rng, radius, strength)
            )
        if len(others) and rng.random() < spill_probability:
            maps[p] = np.maximum(
                maps[p], _blob(vertices, vertices[rng.choice(others)], rng, spill_radius, strength)
            )
    return maps


def _blob(
    vertices: np.ndarray,
    centre: np.ndarray,
    rng: np.random.Generator,
    radius: tuple[float, float],
    strength: tuple[float, float],
) -> np.ndarray:
    r = rng.uniform(*radius)
    d2 = np.sum((vertices - centre) ** 2, axis=1)
    return rng.uniform(*strength) * np.exp2(-d2 / r**2)


def _uniform_surface_points(
    vertices: np.ndarray, indices: np.ndarray, voxel: float = 0.005
) -> np.ndarray:
    """One vertex index per occupied ``voxel`` cube: roughly uniform over the surface
    whatever the local mesh density (small parts keep their primitive's dense vertices)."""
    cells = np.floor(vertices[indices] / voxel).astype(np.int64)
    _, first = np.unique(cells, axis=0, return_index=True)
    return indices[np.sort(first)]


def largest_cluster_medoid(
    points: np.ndarray, n_clusters: int = 3, seed: int = 0, precomputed: bool = False
) -> int:
    """Index of the medoid of the largest k-medoids cluster of ``points`` (N, D).

    With ``precomputed``, ``points`` is instead an (N, N) dissimilarity matrix. FasterPAM
    (``kmedoids``) with BUILD initialisation, Euclidean distances otherwise; ties in cluster
    size go to the cluster whose medoid has the lowest index.
    """
    points = np.asarray(points, dtype=float)
    if len(points) == 0:
        raise ValueError("largest_cluster_medoid: no points")
    distances = points if precomputed else cdist(points, points)
    k = min(n_clusters, len(points))
    if k == 1:
        return int(np.argmin(distances.sum(axis=1)))
    result = kmedoids.fasterpam(distances, k, init="build", random_state=seed, n_cpu=1)
    medoids = np.asarray(result.medoids)
    sizes = np.bincount(np.asarray(result.labels), minlength=k)
    return int(min(medoids[sizes == sizes.max()]))


def representative_contact(
    vertices: np.ndarray,
    maps: np.ndarray,
    threshold: float = AFFORDANCE_THRESHOLD,
    n_clusters: int = 3,
    seed: int = 0,
    max_points: int = 100,
) -> np.ndarray:
    """The representative (V,) contact map of participants' ``maps`` (P, V).

    GRAFF's selection among ContactDB participants, made precise: each participant's
    contact points are the XYZ of its vertices with contact > ``threshold`` (a random
    subsample of at most ``max_points``); two participants are as far apart as the
    symmetric Chamfer distance between their contact points (mean nearest-point distance,
    both ways, averaged); participants are clustered by k-medoids on these distances and
    the map returned is that of the medoid of the largest cluster: the participant whose
    grasp is most like those of the most common group. Stray contact (a spill-over blob)
    makes a participant far from the others, so it is rarely chosen. Participants without
    contact points are ignored; if none has any, the map with the most contact is returned.
    """
    vertices = np.asarray(vertices, dtype=float)
    maps = np.asarray(maps, dtype=float)
    touching = maps > threshold
    who = np.flatnonzero(touching.any(axis=1))
    if len(who) == 0:
        return maps[int(np.argmax(maps.sum(axis=1)))].copy()
    rng = np.random.default_rng(seed)
    clouds = []
    for p in who:
        index = np.flatnonzero(touching[p])
        if len(index) > max_points:
            index = rng.choice(index, size=max_points, replace=False)
        clouds.append(vertices[index])
    points = np.vstack(clouds)
    starts = np.cumsum([0] + [len(cloud) for cloud in clouds[:-1]])
    sizes = np.array([len(cloud) for cloud in clouds])
    # directed[p, q]: mean distance from p's contact points to q's nearest one.
    nearest = np.array([cKDTree(cloud).query(points)[0] for cloud in clouds])
    directed = (np.add.reduceat(nearest, starts, axis=1) / sizes).T
    chamfer = (directed + directed.T) / 2
    return maps[who[largest_cluster_medoid(chamfer, n_clusters, seed, precomputed=True)]].copy()


def make_contact_fn(
    rng: np.random.Generator, n_participants: int = 50, style: GraspStyle | None = None
) -> ContactFn:
    """A ``(vertices, functional_mask) -> contact`` callable for :func:`parts.assemble`:
    simulates ``n_participants`` grasping in ``style`` with ``rng`` and returns their
    representative map."""
    style = style or GraspStyle()

    def contact(vertices: np.ndarray, functional_mask: np.ndarray) -> np.ndarray:
        maps = simulate_participants(
            vertices, functional_mask, rng, n_participants, radius=style.radius, bleed=style.bleed
        )
        return representative_contact(vertices, maps, seed=int(rng.integers(2**31)))

    return contact
