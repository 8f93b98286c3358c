"""First-hit ray casting on a triangle mesh (trimesh + embree), shared by the scanner and the renderer."""
from __future__ import annotations

import numpy as np


def as_trimesh(V, F):
    import trimesh

    return trimesh.Trimesh(np.asarray(V, np.float64), np.asarray(F, np.int64), process=False)


def first_hits(mesh, origins: np.ndarray, directions: np.ndarray):
    """For each ray, the first triangle it hits: (hit: bool[R], tri: int[R] (-1 if none), points: [R,3]).

    ``mesh`` is a trimesh.Trimesh; with embreex installed, ``mesh.ray`` is the embree intersector.
    """
    n = len(origins)
    hit = np.zeros(n, bool)
    tri = np.full(n, -1, np.int64)
    points = np.full((n, 3), np.nan)
    if n == 0:
        return hit, tri, points
    locations, index_ray, index_tri = mesh.ray.intersects_location(origins, directions, multiple_hits=False)
    hit[index_ray] = True
    tri[index_ray] = index_tri
    points[index_ray] = locations
    return hit, tri, points
