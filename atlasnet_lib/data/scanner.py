"""A virtual range scanner: points with normals on the surface an outside observer can see.

AtlasNet's ShapeNet point clouds come from the O-CNN virtual scanner (Wang et al. 2017): orthographic scans
from many directions, keeping the first hit of every ray, so interior faces and hidden parts (the inside of a
car, a chair's hidden cross-bars inside its frame) get no points. Each normal is the hit face's normal, flipped
to face the scanner; on a closed surface that means pointing outward, even when the file's winding is not
consistent.
"""

from __future__ import annotations

import numpy as np

from ..viz.rays import as_trimesh, fibonacci_directions, first_hits

N_POINTS = 30000
N_DIRECTIONS = 32


def _orthographic_rays(direction, resolution, rng):
    """A resolution² grid of parallel rays along ``direction`` covering the unit ball, jittered within cells."""
    helper = np.array([1.0, 0, 0]) if abs(direction[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(direction, helper)
    u /= np.linalg.norm(u)
    v = np.cross(direction, u)
    cell = 2.1 / resolution
    g = (np.arange(resolution) + 0.5) * cell - 1.05
    a, b = np.meshgrid(g, g)
    a = a.ravel() + rng.uniform(-cell / 2, cell / 2, a.size)
    b = b.ravel() + rng.uniform(-cell / 2, cell / 2, b.size)
    origins = -2.0 * direction + a[:, None] * u + b[:, None] * v
    return origins, np.broadcast_to(direction, origins.shape).copy()


def virtual_scan(V, F, n_points=N_POINTS, n_directions=N_DIRECTIONS, resolution=None, seed=0):
    """Scan mesh (V, F) with orthographic ray grids from ``n_directions`` Fibonacci directions about +Y.

    Args:
        V: vertices [v, 3].
        F: triangles [m, 3].
        n_points: how many points to return.
        n_directions: scan directions.
        resolution: rays per side of each direction's grid (default: sized from ``n_points``); doubled, up to
            three times, while the hits are fewer than ``n_points``.
        seed: seed of the rays' jitter and of the subsample.

    Returns:
        (points float32 [n_points, 3], unit normals float32 [n_points, 3] facing the scanner), in the mesh's own
        coordinates: a subsample of the hits, without replacement when there are enough. ``ValueError`` when no
        ray hits.
    """
    V = np.asarray(V, np.float64)
    center = (V.max(0) + V.min(0)) / 2
    radius = np.linalg.norm(V - center, axis=1).max()
    mesh = as_trimesh((V - center) / radius, F)
    face_normals = mesh.face_normals
    rng = np.random.default_rng(seed)
    # 7.5 rays per kept point: about 3 hits per kept point when the shape covers 1/2.5 of each grid; grow the grid
    # if a thin shape returns too few.
    resolution = resolution or int(np.ceil(np.sqrt(3 * n_points / n_directions * 2.5)))
    for _ in range(4):
        pts, nrm = [], []
        for d in fibonacci_directions(n_directions, pole="y"):  # pole +Y, the up axis
            origins, dirs = _orthographic_rays(d, resolution, rng)
            hit, tri, p = first_hits(mesh, origins, dirs)
            n = face_normals[tri[hit]]
            n = np.where((n @ d)[:, None] > 0, -n, n)
            pts.append(p[hit])
            nrm.append(n)
        pts, nrm = np.concatenate(pts), np.concatenate(nrm)
        if len(pts) >= n_points:
            break
        resolution *= 2
    if len(pts) == 0:
        raise ValueError("virtual scan hit nothing")
    keep = rng.choice(len(pts), n_points, replace=len(pts) < n_points)
    points = pts[keep] * radius + center
    normals = nrm[keep] / np.linalg.norm(nrm[keep], axis=1, keepdims=True)
    return points.astype(np.float32), normals.astype(np.float32)
