"""Matplotlib 3D pictures in the project's frame (+Y up, see :mod:`atlasnet_lib.viz.camera`), turned into
matplotlib's Z-up axes by a rotation, never a reflection.

Plotting data (x, y, z) as (x, z, y) would swap two axes: a reflection (determinant -1) that draws every shape as
its mirror image, a left hand as a right hand. :data:`TO_AXES` plots (x, -z, y) instead: +90° about X,
determinant +1. Views are the ray-caster's (azimuth, elevation), converted to matplotlib's ``view_init``, so a
matplotlib panel and a ray-cast panel of the same shape look at it from the same side, and faces are lit by the same
:func:`~atlasnet_lib.viz.camera.shade`.

    fig = plt.figure(); ax = fig.add_subplot(projection="3d")
    draw_mesh(ax, V, F, patch_colors(ids))      # azimuth 30, elevation 25: an object's front, three-quarter
    frame(ax, 0.8, title="25 patches")          # the cube [-0.8, 0.8]^3, axes hidden
"""

from __future__ import annotations

import numpy as np

from .. import checks
from .camera import AZIMUTH, ELEVATION, shade, view_direction
from .raycast import rgb01, vertex_to_face_colors

__all__ = ["TO_AXES", "to_axes", "set_view", "draw_mesh", "draw_points", "frame"]

# data (x, y up, z) -> matplotlib axes (x, -z, y up): a rotation by +90° about X (det +1).
TO_AXES = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
EDGES = dict(edgecolor=(0.15, 0.15, 0.15, 0.45), linewidths=0.15)


def to_axes(P) -> np.ndarray:
    """Points [..., 3] of the data frame in matplotlib's axes coordinates."""
    return np.asarray(P, np.float64) @ TO_AXES.T


def set_view(ax, azimuth: float = AZIMUTH, elevation: float = ELEVATION):
    """Look at ``ax`` from the view (azimuth, elevation) of :func:`~atlasnet_lib.viz.camera.camera_frame`.

    matplotlib's camera for ``view_init(elev, azim)`` sits along (cos e cos a, cos e sin a, sin e) in axes
    coordinates; through :data:`TO_AXES` that is the data direction (cos e cos a, sin e, -cos e sin a), which is the
    ray-caster's (sin az cos el, sin el, -cos az cos el) for e = el and a = 90° - az."""
    ax.view_init(elev=elevation, azim=90.0 - azimuth)


def draw_mesh(
    ax,
    V,
    F,
    vertex_colors=None,
    face_colors=None,
    edges: bool = False,
    azimuth: float = AZIMUTH,
    elevation: float = ELEVATION,
):
    """Add a flat-shaded mesh to the 3D axes ``ax`` and look at it from (azimuth, elevation).

    Args:
        ax: matplotlib 3D axes (``projection="3d"``).
        V: vertices [n, 3] in the data frame (+Y up).
        F: triangles [m, 3].
        vertex_colors: [n, 3|4] (each face takes the colour two of its vertices share), or None.
        face_colors: [m, 3|4], or None; not both. Colours are uint8 0..255 or floats in [0, 1], default grey, as
            :func:`~atlasnet_lib.viz.raycast.render_mesh`.
        edges: draw the triangle edges too (so that a change of resolution shows).
        azimuth, elevation: the view, in degrees; it also sets the shading.

    Returns:
        The ``Poly3DCollection``.
    """
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    V, F = checks.mesh(V, F, "draw_mesh")
    if vertex_colors is not None and face_colors is not None:
        raise checks.InputError("draw_mesh: give vertex_colors or face_colors, not both")
    if face_colors is not None:
        base = rgb01(face_colors, len(F), "draw_mesh: face_colors")
    else:
        base = vertex_to_face_colors(
            F, None if vertex_colors is None else rgb01(vertex_colors, len(V), "draw_mesh: vertex_colors")
        )
    tris = V[F]
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True).clip(1e-12)
    # matplotlib's projection is close to orthographic: one view direction lights every face.
    rgb = np.clip(base * shade(normals, view_direction(azimuth, elevation))[:, None], 0, 1)
    collection = Poly3DCollection(to_axes(tris), facecolors=rgb, **(EDGES if edges else dict(edgecolor="none")))
    ax.add_collection3d(collection)
    set_view(ax, azimuth, elevation)
    return collection


def draw_points(ax, points, colors="0.25", size: float = 1.0, azimuth: float = AZIMUTH, elevation: float = ELEVATION):
    """Scatter points on the 3D axes ``ax`` and look at them from (azimuth, elevation).

    Args:
        ax: matplotlib 3D axes.
        points: [n, 3] in the data frame.
        colors: one per point ([n, 3|4], uint8 0..255 or floats in [0, 1]) or one matplotlib colour string.
        size: marker area, in points^2 (matplotlib's ``s``).
        azimuth, elevation: the view, in degrees.

    Returns:
        The scatter's ``PathCollection``.
    """
    P = to_axes(checks.points(points, "draw_points: points"))
    c = colors if isinstance(colors, str) else rgb01(colors, len(P), "draw_points: colors")
    collection = ax.scatter(P[:, 0], P[:, 1], P[:, 2], s=size, c=c, linewidths=0, depthshade=False)
    set_view(ax, azimuth, elevation)
    return collection


def frame(
    ax, extent=1.0, zoom: float = 1.3, title: str | None = None, fontsize: float | None = 9, margin: float = 1.02
):
    """Set the axis limits, aspect and title of a 3D panel, axes hidden.

    Args:
        ax: matplotlib 3D axes.
        extent: a half-width ``h`` (the cube [-h, h]^3, the same for every panel of a figure so their scales
            compare) or points [n, 3] of the data frame (a box ``margin`` times their bounding box, one data unit
            the same length along every axis).
        zoom: matplotlib's ``set_box_aspect`` zoom.
        title: the panel's title, or None.
        fontsize: the title's size (None: matplotlib's default).
        margin: the box around points, as a multiple of their bounding box.
    """
    if np.ndim(extent) == 0:
        mid, half = np.zeros(3), np.full(3, float(extent))
    else:
        A = to_axes(checks.points(extent, "frame: extent"))
        lo, hi = A.min(0), A.max(0)
        mid, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, max((hi - lo).max() * 0.02, 1e-9)) * margin
    for set_lim, m, h in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid, half):
        set_lim(m - h, m + h)
    ax.set_box_aspect(tuple(half / half.max()), zoom=zoom)
    ax.set_axis_off()
    if title is not None:
        ax.set_title(title, fontsize=fontsize)
