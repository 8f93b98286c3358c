"""Reading one triangle mesh safely: plain arrays out, or one ``MeshError`` that names the file and the problem."""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np


class MeshError(ValueError):
    """A mesh file that cannot serve as a shape: unreadable, empty, non-finite or degenerate."""

    def __init__(self, path, problem: str):
        self.path, self.problem = str(path), problem
        super().__init__(f"{path}: {problem}")


@dataclass
class Mesh:
    V: np.ndarray                    # (n, 3) float64 vertices
    F: np.ndarray                    # (m, 3) int64 triangles
    colors: np.ndarray | None = None  # (n, 3) float32 RGB in [0, 1], or None when the file has no colour


def check_mesh(V, F, path="<array>") -> None:
    """Raise MeshError unless (V, F) is a usable triangle mesh."""
    V, F = np.asarray(V), np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise MeshError(path, f"empty mesh: no triangles or vertices could be read (vertex array shape {V.shape})")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise MeshError(path, f"empty mesh: no triangles (face array shape {F.shape})")
    if not np.isfinite(V).all():
        raise MeshError(path, f"non-finite vertices: {int((~np.isfinite(V).all(1)).sum())} of {len(V)} "
                              "have NaN or inf coordinates")
    if F.min() < 0 or F.max() >= len(V):
        raise MeshError(path, f"face indices out of range [0, {len(V)})")
    extent = V.max(0) - V.min(0)
    if extent.max() <= 0 or (extent / extent.max()).min() < 1e-6:
        # A flat or point-like bounding box cannot be normalised to a unit ball/box without blowing up an axis.
        raise MeshError(path, f"degenerate mesh: bounding box extent {extent.tolist()} is flat")
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not area.sum() > 1e-12 * extent.max() ** 2:
        raise MeshError(path, "degenerate mesh: every triangle has zero area")


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Load any file trimesh reads as one mesh (scenes are flattened with their node transforms)."""
    import trimesh

    if not os.path.isfile(path):
        raise MeshError(path, "unreadable: file does not exist")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for a broken file; report them all the same way
        raise MeshError(path, f"unreadable: {type(exc).__name__}: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(path, f"empty mesh: file holds no triangles ({type(mesh).__name__})")
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    check_mesh(V, F, path)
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
