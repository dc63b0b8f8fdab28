"""Shared convex-piece shapes for the built-in objects, and settling into a rest pose.

Everything here returns convex solids (or lists of them) ready to become :class:`Part`
meshes: swept bars (tool handles, C-shaped handles, finger loops), solids of revolution,
thin-walled vessels built from wall segments (so the interior stays hollow in collision),
and :func:`settle`, which turns a designed object into the stable pose it would fall into
(:func:`rest_rotation`).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import trimesh
from trimesh.transformations import rotation_matrix

from graff.objects.parts import Part, box, hull


# --------------------------------------------------------------- cross-sections
def rounded_rect(
    width: float, height: float, radius: float | None = None, n_arc: int = 3
) -> np.ndarray:
    """Convex rounded rectangle (N, 2) centred at the origin, ``width`` (u) x ``height`` (v).

    The corner ``radius`` defaults to 0.3 of the smaller side; the straight bottom side is
    what a lying handle rests on.
    """
    r = min(width, height) * 0.3 if radius is None else radius
    corners = [
        (width / 2 - r, height / 2 - r),
        (-width / 2 + r, height / 2 - r),
        (-width / 2 + r, -height / 2 + r),
        (width / 2 - r, -height / 2 + r),
    ]
    points: list[tuple[float, float]] = []
    for k, (cu, cv) in enumerate(corners):
        angles = np.linspace(k * np.pi / 2, (k + 1) * np.pi / 2, n_arc + 1)
        points.extend(zip(cu + r * np.cos(angles), cv + r * np.sin(angles), strict=True))
    return np.asarray(points)


def ellipse(width: float, height: float, n: int = 16) -> np.ndarray:
    """Ellipse (n, 2) of full extents ``width`` x ``height``."""
    angles = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([width / 2 * np.cos(angles), height / 2 * np.sin(angles)])


def regular_polygon(n: int, apothem: float) -> np.ndarray:
    """Regular n-gon (n, 2) with a flat side at the bottom (v = -apothem)."""
    radius = apothem / np.cos(np.pi / n)
    angles = -np.pi / 2 + np.pi / n + 2 * np.pi * np.arange(n) / n
    return radius * np.column_stack([np.cos(angles), np.sin(angles)])


# ---------------------------------------------------------------------- solids
def box_points(size: Sequence[float], centre: Sequence[float]) -> np.ndarray:
    """The 8 corners (8, 3) of a box of full extents ``size`` at ``centre``, for hulls."""
    return box(size).vertices + np.asarray(centre, dtype=float)


def extrude(outline: np.ndarray, z0: float, z1: float) -> trimesh.Trimesh:
    """Convex prism: the (N, 2) xy ``outline`` between heights ``z0`` and ``z1``."""
    outline = np.asarray(outline, dtype=float)
    n = len(outline)
    return hull(np.vstack([np.column_stack([outline, np.full(n, z)]) for z in (z0, z1)]))


# ---------------------------------------------------------------------- sweeps
def sweep(
    path: np.ndarray,
    sections: np.ndarray | Sequence[np.ndarray],
    up: npt.ArrayLike = (0.0, 0.0, 1.0),
    closed: bool = False,
) -> list[trimesh.Trimesh]:
    """Convex pieces along a polyline: piece k is the hull of cross-sections k and k + 1.

    Each section (N, 2) is placed perpendicular to the path: its u axis is ``up x tangent``
    and its v axis is ``up`` made perpendicular to the tangent (so for a path along +x with
    ``up`` = +z, u = +y and v = +z). ``sections`` is one profile for every station or one
    per station; ``closed`` joins the last station to the first (a ring).
    """
    path = np.asarray(path, dtype=float)
    n = len(path)
    if isinstance(sections, np.ndarray) and sections.ndim == 2:
        profiles = [sections] * n
    else:
        profiles = list(sections)
    if closed:
        tangents = np.roll(path, -1, axis=0) - np.roll(path, 1, axis=0)
    else:
        tangents = np.gradient(path, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    up = np.asarray(up, dtype=float)
    placed = []
    for point, tangent, profile in zip(path, tangents, profiles, strict=True):
        v_axis = up - np.dot(up, tangent) * tangent
        v_axis /= np.linalg.norm(v_axis)
        u_axis = np.cross(v_axis, tangent)
        placed.append(point + profile[:, :1] * u_axis + profile[:, 1:] * v_axis)
    pairs = [(k, (k + 1) % n) for k in range(n if closed else n - 1)]
    return [hull(np.vstack([placed[a], placed[b]])) for a, b in pairs]


def along_x(
    stations: npt.ArrayLike, sections: np.ndarray | Sequence[np.ndarray]
) -> list[trimesh.Trimesh]:
    """:func:`sweep` along the x axis through x = ``stations`` (u = +y, v = +z)."""
    xs = np.asarray(stations, dtype=float)
    return sweep(np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)]), sections)


def tool_handle(
    length: float,
    width: float,
    thickness: float,
    segments: int = 4,
    bulge: float = 0.08,
    flare: float = 0.15,
    curve: float = 0.0,
) -> list[trimesh.Trimesh]:
    """A lying tool handle from x = 0 to x = ``length``: flat-bottomed rounded section,
    ``width`` across (y) and ``thickness`` up (z), swelling by ``bulge`` in the middle and
    flaring by ``flare`` at the butt end (x = length); ``curve`` bows it sideways (m)."""
    s = np.linspace(0.0, 1.0, segments + 1)
    path = np.column_stack([s * length, curve * np.sin(np.pi * s), np.zeros_like(s)])
    scale = 1.0 + bulge * np.sin(np.pi * s) + flare * s**6
    sections = [rounded_rect(width * k, thickness * k) for k in scale]
    return sweep(path, sections)


def arc_handle(
    top: npt.ArrayLike,
    bottom: npt.ArrayLike,
    reach: float,
    width: float,
    thickness: float,
    segments: int = 5,
) -> list[trimesh.Trimesh]:
    """A C-shaped handle (mug, teapot) in the xz plane from ``top`` to ``bottom`` (xz
    attachment points), bulging ``reach`` towards +x; ``width`` along y, ``thickness`` radial."""
    top, bottom = np.asarray(top, dtype=float), np.asarray(bottom, dtype=float)
    theta = np.linspace(0.0, np.pi, segments + 1)
    centre = (top + bottom) / 2
    half = (top[1] - bottom[1]) / 2
    x = centre[0] + (top[0] - centre[0]) * np.cos(theta) + reach * np.sin(theta)
    z = centre[1] + half * np.cos(theta)
    path = np.column_stack([x, np.zeros_like(x), z])
    return sweep(path, rounded_rect(thickness, width), up=(0.0, 1.0, 0.0))


def loop(
    centre: npt.ArrayLike,
    radii: Sequence[float],
    band: float,
    thickness: float,
    segments: int = 8,
) -> list[trimesh.Trimesh]:
    """A flat elliptical ring (finger loop, box-end wrench) lying in the xy plane.

    ``radii`` are the ring's centre-line semi-axes; ``band`` its radial width, ``thickness``
    its height (its bottom at ``centre``'s z - thickness / 2).
    """
    angles = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    path = np.column_stack(
        [radii[0] * np.cos(angles), radii[1] * np.sin(angles), np.zeros(segments)]
    ) + np.asarray(centre, dtype=float)
    return sweep(path, rounded_rect(band, thickness), closed=True)


# ----------------------------------------------------------- solids of revolution
def revolve(profile: np.ndarray, sections: int = 24) -> trimesh.Trimesh:
    """Convex solid of revolution about z: hull of rings through the (radius, z) ``profile``."""
    angles = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    points = [np.column_stack([ring * max(r, 1e-4), np.full(sections, z)]) for r, z in profile]
    return hull(np.vstack(points))


def vessel_wall(
    profile: np.ndarray, wall: float, count: int = 12, arc_points: int = 3
) -> list[trimesh.Trimesh]:
    """The wall of a thin-walled open vessel (mug, pan, teapot body) as convex segments.

    ``profile`` (K, 2) lists the outer (radius, z) from the bottom (z = 0) to the rim; the
    wall is ``wall`` thick (horizontally) and split into ``count`` angular segments per
    profile band, each with a curved outer face (``arc_points`` subdivisions) and a flat
    inner face. Together with :func:`vessel_base` the interior stays empty, so the vessel
    is concave in collision as it is in reality.
    """
    profile = np.asarray(profile, dtype=float)
    walls = []
    for (r0, z0), (r1, z1) in itertools.pairwise(profile):
        for k in range(count):
            a = 2 * np.pi * (k + np.linspace(0.0, 1.0, arc_points + 1)) / count
            ring = np.column_stack([np.cos(a), np.sin(a)])
            points = []
            for r, z in ((r0, z0), (r1, z1)):
                points.append(np.column_stack([ring * r, np.full(len(a), z)]))
                points.append(np.column_stack([ring[[0, -1]] * (r - wall), [z, z]]))
            walls.append(hull(np.vstack(points)))
    return walls


def vessel_base(
    profile: np.ndarray, wall: float, base: float, sections: int = 36
) -> trimesh.Trimesh:
    """Base disc of a :func:`vessel_wall` vessel: ``base`` thick, overlapping the wall's foot."""
    profile = np.asarray(profile, dtype=float)
    r_top = np.interp(base, profile[:, 1], profile[:, 0]) - wall / 2
    return revolve(np.array([[profile[0, 0] - wall / 2, 0.0], [r_top, base]]), sections)


# --------------------------------------------------------------------- settling
def settle(parts: Sequence[Part]) -> list[Part]:
    """``parts`` rotated into the stable pose the object falls into from its designed pose
    (:func:`rest_rotation`)."""
    transform = rest_rotation(parts)
    return [p.moved(transform) for p in parts]


def rest_rotation(parts: Sequence[Part]) -> np.ndarray:
    """4x4 rotation (about the centre of mass) into the pose the object falls into.

    Quasi-static toppling on the convex hull of all parts with a uniform-density centre of
    mass: start on the hull face below the centre of mass and roll over the edge the centre
    of mass projects beyond until it projects inside the support face, then rotate that
    face's normal to -z (the smallest rotation, so the object keeps its heading).
    """
    solids = [trimesh.convex.convex_hull(p.mesh.vertices) for p in parts]
    volumes = np.array([s.volume for s in solids])
    com = np.sum([v * s.center_mass for v, s in zip(volumes, solids, strict=True)], axis=0)
    com /= volumes.sum()
    shape = trimesh.convex.convex_hull(np.vstack([s.vertices for s in solids]))
    triangles, normals = shape.triangles, shape.face_normals
    neighbours: dict[tuple[int, int], int] = {}
    for f, corners in enumerate(shape.faces):
        for i in range(3):
            neighbours[(corners[i], corners[(i + 1) % 3])] = f
    face = _face_below(triangles, normals, com)
    for _ in range(len(shape.faces)):
        foot = com - np.dot(com - triangles[face, 0], normals[face]) * normals[face]
        bary = _barycentric(triangles[face], foot)
        worst = int(np.argmin(bary))
        if bary[worst] >= -1e-9:
            break
        a, b = shape.faces[face][(worst + 1) % 3], shape.faces[face][(worst + 2) % 3]
        face = neighbours[(b, a)]
    normal = normals[face]
    axis = np.cross(normal, [0.0, 0.0, -1.0])
    angle = float(np.arccos(np.clip(-normal[2], -1.0, 1.0)))
    if np.linalg.norm(axis) < 1e-12 or angle < 1e-9:
        return np.eye(4)
    return rotation_matrix(angle, axis / np.linalg.norm(axis), point=com)


def _face_below(triangles: np.ndarray, normals: np.ndarray, point: np.ndarray) -> int:
    """Index of the downward-facing hull face straight below ``point``."""
    best, best_z = -1, np.inf
    for f in np.flatnonzero(normals[:, 2] < -1e-9):
        bary = _barycentric(triangles[f][:, :2], point[:2])
        if bary.min() >= -1e-9:
            z = triangles[f, :, 2] @ bary
            if z < best_z:
                best, best_z = int(f), z
    return best


def _barycentric(triangle: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of ``point`` in ``triangle`` (3, D), D = 2 or 3."""
    a, b, c = triangle
    m = np.column_stack([b - a, c - a])
    uv = np.linalg.lstsq(m, point - a, rcond=None)[0]
    return np.array([1.0 - uv.sum(), uv[0], uv[1]])
