"""Matplotlib renderings of objects with their contact maps (no OpenGL needed).

Figures are made without pyplot, so importing this module never changes the backend.

:func:`render_asset` draws one asset's visual mesh, each face coloured by its vertices'
mean contact from grey (0) to red (1); :func:`contact_sheet` lays many out on a grid.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.colors import LightSource, LinearSegmentedColormap, to_rgba
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import Axes3D
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from graff.objects.asset import ObjectAsset

CONTACT_CMAP = LinearSegmentedColormap.from_list(
    "contact", [(0.72, 0.72, 0.72), (0.85, 0.05, 0.05)]
)
"""Contact colour map: grey at 0, red at 1."""
VIEW = (30.0, -60.0)
"""Default view: elevation and azimuth, degrees (objects' +x handles face the viewer's right)."""


def render_asset(
    asset: ObjectAsset,
    target: str | Path | Axes3D,
    title: str | None = None,
    max_faces: int = 150000,
    elev: float = VIEW[0],
    azim: float = VIEW[1],
) -> Axes3D | Path:
    """Draw ``asset`` with its contact map into an Axes3D, or into a new image at a path.

    Faces are coloured by mean vertex contact (grey 0 -> red 1; the asset's ``rgba`` when
    it has no contact map) and shaded; meshes over ``max_faces`` are decimated by vertex
    clustering; back faces are culled when the winding is consistent. Axes are equal and
    cubic, so proportions are true. Returns the axes, or the written path.
    """
    if isinstance(target, Axes3D):
        _draw(asset, target, title, max_faces, elev, azim)
        return target
    path = Path(target)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(4, 4))
    _draw(asset, fig.add_subplot(projection="3d"), title, max_faces, elev, azim)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def contact_sheet(
    assets: Sequence[ObjectAsset], path: str | Path, cols: int = 6, max_faces: int = 150000
) -> Path:
    """Save a grid of :func:`render_asset` views of ``assets`` (titled name, split, extents)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = math.ceil(len(assets) / cols)
    fig = Figure(figsize=(3.2 * cols, 3.4 * rows))
    for k, asset in enumerate(assets):
        size = " x ".join(f"{100 * e:.0f}" for e in asset.rest_extents)
        title = f"{asset.name} ({asset.split})\n{size} cm"
        _draw(asset, fig.add_subplot(rows, cols, k + 1, projection="3d"), title, max_faces, *VIEW)
    fig.suptitle("contact: grey 0 -> red 1 (affordance region > 0.5)", y=0.995)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return path


def _draw(
    asset: ObjectAsset, ax: Axes3D, title: str | None, max_faces: int, elev: float, azim: float
) -> None:
    vertices = np.asarray(asset.visual.vertices)
    faces = np.asarray(asset.visual.faces)
    contact = asset.contact if asset.contact is not None else np.zeros(len(vertices))
    vertices, faces, contact = _decimate(vertices, faces, contact, max_faces)
    if asset.visual.is_winding_consistent:  # outward normals: hidden back faces can go
        faces = _facing(vertices, faces, elev, azim)
    if asset.contact is None:
        colours = np.tile(
            to_rgba(asset.metadata.get("rgba", (0.75, 0.72, 0.68, 1.0))), (len(faces), 1)
        )
    else:
        colours = CONTACT_CMAP(contact[faces].mean(axis=1))
    mesh = Poly3DCollection(
        vertices[faces],
        facecolors=colours,
        shade=True,
        lightsource=LightSource(azdeg=225, altdeg=45),
        linewidths=0.0,
        antialiased=False,
    )
    ax.add_collection3d(mesh)
    centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
    half = 0.55 * np.ptp(vertices, axis=0).max()
    ax.set(
        xlim=(centre[0] - half, centre[0] + half),
        ylim=(centre[1] - half, centre[1] + half),
        zlim=(centre[2] - half, centre[2] + half),
    )
    ax.set_box_aspect((1, 1, 1), zoom=1.3)
    ax.view_init(elev=elev, azim=azim)
    ax.set_proj_type("ortho")
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)


def _decimate(
    vertices: np.ndarray, faces: np.ndarray, values: np.ndarray, max_faces: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertex-clustering decimation to about ``max_faces`` (values averaged per cluster)."""
    if len(faces) <= max_faces:
        return vertices, faces, values
    tri = vertices[faces]
    area = (
        0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    )
    cell = math.sqrt(2.0 * area / max_faces)
    _, cluster, counts = np.unique(
        np.floor(vertices / cell).astype(np.int64), axis=0, return_inverse=True, return_counts=True
    )
    cluster = cluster.ravel()
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, cluster, vertices)
    merged_values = np.bincount(cluster, weights=values, minlength=len(counts)) / counts
    new_faces = cluster[faces]
    keep = (
        (new_faces[:, 0] != new_faces[:, 1])
        & (new_faces[:, 1] != new_faces[:, 2])
        & (new_faces[:, 0] != new_faces[:, 2])
    )
    return merged / counts[:, None], new_faces[keep], merged_values


def _facing(vertices: np.ndarray, faces: np.ndarray, elev: float, azim: float) -> np.ndarray:
    """Back-face culling for an orthographic view from (``elev``, ``azim``) degrees."""
    e, a = np.radians(elev), np.radians(azim)
    eye = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return faces[normals @ eye > 0]
