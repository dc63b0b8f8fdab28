"""Simulated participants' contact maps and the representative-map selection."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from graff.objects.contact import (
    largest_cluster_medoid,
    make_contact_fn,
    representative_contact,
    simulate_participants,
)


def _blobs(sizes: tuple[int, ...], seed: int = 0) -> tuple[np.ndarray, list[np.ndarray]]:
    """Well separated 3D Gaussian blobs (1 cm spread, 1 m apart) and each one's indices."""
    rng = np.random.default_rng(seed)
    points, members, start = [], [], 0
    for k, size in enumerate(sizes):
        points.append(rng.normal(scale=0.01, size=(size, 3)) + np.array([k * 1.0, 0.0, 0.0]))
        members.append(np.arange(start, start + size))
        start += size
    return np.vstack(points), members


def _true_medoid(points: np.ndarray, members: np.ndarray) -> int:
    within = cdist(points[members], points[members]).sum(axis=1)
    return int(members[np.argmin(within)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_largest_cluster_medoid_picks_the_medoid_of_the_biggest_blob(seed: int) -> None:
    points, members = _blobs((10, 30, 5), seed)
    found = largest_cluster_medoid(points, n_clusters=3, seed=seed)
    assert found == _true_medoid(points, members[1])


def test_largest_cluster_medoid_accepts_a_distance_matrix() -> None:
    points, members = _blobs((12, 4, 20))
    found = largest_cluster_medoid(cdist(points, points), n_clusters=3, precomputed=True)
    assert found == largest_cluster_medoid(points, n_clusters=3) == _true_medoid(points, members[2])


def test_largest_cluster_medoid_with_fewer_points_than_clusters() -> None:
    points = np.array([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0]])
    assert largest_cluster_medoid(points[:1], n_clusters=3) == 0
    assert largest_cluster_medoid(points, n_clusters=1) == 1
    with pytest.raises(ValueError, match="no points"):
        largest_cluster_medoid(np.zeros((0, 3)))


def _line(n: int = 100) -> np.ndarray:
    """Vertices 1 cm apart along x."""
    return np.column_stack([np.arange(n) * 0.01, np.zeros(n), np.zeros(n)])


def _interval_maps(intervals: list[list[tuple[int, int]]], n: int = 100) -> np.ndarray:
    maps = np.zeros((len(intervals), n))
    for p, spans in enumerate(intervals):
        for lo, hi in spans:
            maps[p, lo:hi] = 0.9
    return maps


def test_representative_is_the_medoid_participant_of_the_largest_group() -> None:
    # Three people hold x = 0-0.12 m, two hold x = 0.5-0.61 m, one holds the first
    # place plus a stray spot: the middle member of the first group is representative.
    maps = _interval_maps(
        [[(0, 10)], [(1, 11)], [(2, 12)], [(50, 60)], [(51, 61)], [(1, 11), (80, 86)]]
    )
    chosen = representative_contact(_line(), maps, n_clusters=3)
    np.testing.assert_array_equal(chosen, maps[1])


def test_representative_ignores_empty_maps_and_falls_back_to_the_strongest() -> None:
    maps = _interval_maps([[], [(10, 20)], [], [(11, 21)], [(12, 22)]])
    np.testing.assert_array_equal(representative_contact(_line(), maps, n_clusters=1), maps[3])
    faint = np.array([[0.1] * 100, [0.3] * 100, [0.2] * 100])
    np.testing.assert_array_equal(representative_contact(_line(), faint), faint[1])


def _handle_and_body() -> tuple[np.ndarray, np.ndarray]:
    """A 10 cm 'handle' line of points next to a 10 x 10 cm 'body' sheet 2 cm away."""
    handle = np.column_stack([np.linspace(0, 0.1, 50), np.zeros(50), np.zeros(50)])
    gx, gy = np.meshgrid(np.linspace(0, 0.1, 20), np.linspace(0.02, 0.12, 20))
    body = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    return np.vstack([handle, body]), np.arange(len(handle) + len(body)) < len(handle)


def test_participants_hold_the_functional_part() -> None:
    vertices, functional = _handle_and_body()
    maps = simulate_participants(
        vertices, functional, np.random.default_rng(0), spill_probability=0.0
    )
    assert maps.shape == (50, len(vertices))
    assert maps.min() >= 0.0 and maps.max() <= 1.0
    assert (maps[:, functional] > 0.5).any(axis=1).all(), "everyone touches the handle"
    assert maps[:, ~functional].max() <= 0.4, "without spill-over only weak bleed reaches the body"
    sizes = (maps > 0.5).sum(axis=1)
    assert sizes.min() < sizes.max(), "participants differ"


def test_spill_over_reaches_other_parts_near_the_functional_part() -> None:
    vertices, functional = _handle_and_body()
    maps = simulate_participants(
        vertices, functional, np.random.default_rng(1), spill_probability=1.0
    )
    assert (maps[:, ~functional] > 0.5).any(axis=1).all()
    far = ~functional & (vertices[:, 1] > 0.1)
    peaks = np.argmax(np.where(functional, 0.0, maps), axis=1)
    assert not far[peaks].any(), "spill-over blobs centre within 4 cm of the handle"


def test_contact_fn_is_deterministic_and_uses_the_functional_part() -> None:
    vertices, functional = _handle_and_body()
    first = make_contact_fn(np.random.default_rng(5))(vertices, functional)
    second = make_contact_fn(np.random.default_rng(5))(vertices, functional)
    np.testing.assert_array_equal(first, second)
    assert (first > 0.5).any()
    assert functional[first > 0.5].mean() > 0.8
