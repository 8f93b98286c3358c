"""Flat pictures of UV layouts, to put beside the 3D view as libigl's tutorials do (``subplot(v, f, uv=uv)`` next to
``subplot(uv, f)``): the triangles of a chart, or of a packed atlas, in the UV plane, one colour per face.

    fig, ax = plt.subplots()
    draw_uv(ax, UV, F, parameterization.distortion_colors(d.stretch), title="stretch")  # light 1, dark >= 4
"""

from __future__ import annotations

from .. import checks
from .raycast import rgb01

__all__ = ["draw_uv"]


def draw_uv(ax, uv, faces, face_colors, title: str | None = None, fontsize: float = 10, limits=(0.0, 1.0)):
    """Fill the UV triangles of a layout on the 2D axes ``ax``: equal aspect, ticks hidden.

    Args:
        ax: matplotlib 2D axes.
        uv: [n, 2] UV coordinates.
        faces: [m, 3] triangles indexing ``uv`` (may be empty).
        face_colors: [m, 3|4], uint8 0..255 or floats in [0, 1], face k in ``face_colors[k]`` (e.g.
            ``parameterization.distortion_colors`` of a per-face measure).
        title: the panel's title, or None.
        fontsize: the title's size.
        limits: (lo, hi) shown on both axes (the unit square of one patch or of a packed atlas).

    Returns:
        The ``PolyCollection``.
    """
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    from matplotlib.collections import PolyCollection

    uv = checks.points(uv, "draw_uv: uv", dims=2)
    F = checks.faces(faces, len(uv), "draw_uv: faces", allow_empty=True)
    colors = rgb01(face_colors, len(F), "draw_uv: face_colors")
    # No edges and no antialiasing (matplotlib's tripcolor does the same): antialiased edge-less triangles leave
    # light hairlines along every shared edge, a mesh pattern that is not in the data.
    collection = PolyCollection(uv[F], facecolors=colors, edgecolors="none", linewidths=0.25, antialiaseds=False)
    ax.add_collection(collection)
    ax.set_aspect("equal")
    ax.set_xlim(*limits), ax.set_ylim(*limits)
    ax.set_xticks([]), ax.set_yticks([])
    if title is not None:
        ax.set_title(title, fontsize=fontsize)
    return collection
