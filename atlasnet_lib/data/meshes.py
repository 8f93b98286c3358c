"""Reading one triangle mesh safely: plain arrays out, or one ``checks.InputError`` naming the file and the problem."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .. import checks
from ..checks import InputError


@dataclass
class Mesh:
    """A triangle mesh as plain arrays, with its vertex colours when the file has any."""

    V: np.ndarray  # (n, 3) float64 vertices
    F: np.ndarray  # (m, 3) int64 triangles
    colors: np.ndarray | None = None  # (n, 3) float32 RGB in [0, 1], or None when the file has no colour


def _check_not_degenerate(V, F, path) -> None:
    extent = V.max(0) - V.min(0)
    if extent.max() <= 0 or (extent / extent.max()).min() < 1e-6:
        # A flat or point-like bounding box cannot be normalised to a unit ball/box without blowing up an axis.
        raise InputError(f"{path}: degenerate mesh: bounding box extent {extent.tolist()} is flat")
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not area.sum() > 1e-12 * extent.max() ** 2:
        raise InputError(f"{path}: degenerate mesh: every triangle has zero area")


def _what_without_faces(path) -> str:
    """ "3 vertices and no faces" (or "no vertices and no faces"): ``force="mesh"`` drops the vertices of a face-less
    OBJ, so the file is read again as trimesh sees it (a point cloud, a scene, a path) to count them."""
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    try:
        loaded = trimesh.load(path, process=False)
    except Exception:  # noqa: BLE001 -- the count only words the message
        return "no faces"
    parts = loaded.geometry.values() if isinstance(loaded, trimesh.Scene) else [loaded]
    n = sum(len(getattr(part, "vertices", ())) for part in parts)
    return f"{n} vert{'ex' if n == 1 else 'ices'} and no faces" if n else "no vertices and no faces (an empty mesh)"


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Load any file trimesh reads as one :class:`Mesh` (scenes are flattened with their node transforms).

    Colours: per-vertex colours as they are, per-face colours spread to the vertices, else None. Raises one
    ``InputError`` naming the file for a missing, unreadable, empty, face-less, non-finite or degenerate (flat,
    zero-area) mesh."""
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    if not os.path.isfile(path):
        raise InputError(f"{path}: unreadable: file does not exist")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for a broken file; report them all the same way
        raise InputError(f"{path}: unreadable: {type(exc).__name__}: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(
            f"{path}: {_what_without_faces(path)}: a mesh needs faces to sample a surface; give a mesh "
            "or a point cloud (.xyz/.npy/.ply)"
        )
    V, F = checks.mesh(mesh.vertices, np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3), str(path))
    _check_not_degenerate(V, F, path)
    colors = None
    if mesh.visual.kind == "vertex":
        rgba = np.asarray(mesh.visual.vertex_colors)
        if len(rgba) == len(V):
            colors = rgba[:, :3].astype(np.float32) / 255.0
    elif mesh.visual.kind == "face":
        # Spread face colours to vertices (last writer wins): good enough for shading renders.
        rgba = np.asarray(mesh.visual.face_colors)
        colors = np.zeros((len(V), 3), np.float32)
        colors[F.ravel()] = np.repeat(rgba[:, :3], 3, axis=0) / 255.0
    return Mesh(V, F, colors)
