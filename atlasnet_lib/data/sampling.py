"""Points on a mesh's surface: the area-uniform sample a mesh source draws its items from, and the fixed sample
that normalises it (a mesh source has no cached cloud to take its normalisation from)."""

from __future__ import annotations

import numpy as np


def sample_surface(V, F, n, rng):
    """``n`` points drawn uniformly by area on the mesh, with the unit normal of the face each one lies on.

    Args:
        V: vertices [v, 3].
        F: triangles [m, 3], integer indices into ``V``.
        n: how many points (faces are drawn with replacement).
        rng: the ``np.random.Generator`` that draws them.

    Returns:
        (points float32 [n, 3], normals float32 [n, 3]), in the frame of ``V``.
    """
    V, F = np.asarray(V, np.float64), np.asarray(F)
    # Written out by component (and only the chosen faces gathered twice): the same numbers as np.cross and
    # np.linalg.norm, bit for bit, but faster -- this runs for every training item of a mesh source.
    a = V[F[:, 0]]
    e1, e2 = V[F[:, 1]] - a, V[F[:, 2]] - a
    cross = np.empty_like(e1)
    cross[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    cross[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    cross[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    area = np.sqrt(np.einsum("ij,ij->i", cross, cross))
    face = rng.choice(len(F), n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    points = a[face] + u[:, None] * e1[face] + v[:, None] * e2[face]
    normals = cross[face] / np.maximum(area[face], 1e-30)[:, None]
    return points.astype(np.float32), normals.astype(np.float32)


NORMALIZATION_SAMPLES = 30000


def normalization_cloud(V, F):
    """The fixed surface sample (NORMALIZATION_SAMPLES points, generator seeded 0) that normalises a mesh source
    without a cached cloud: ``normalization_params(normalization_cloud(V, F), mode)`` is exactly what
    ``ShapeDataset.normalization_of`` returns for it."""
    return sample_surface(V, F, NORMALIZATION_SAMPLES, np.random.default_rng(0))[0]
