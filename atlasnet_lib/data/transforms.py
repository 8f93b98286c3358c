"""Normalisation and training-time augmentation, as the official AtlasNet ``pointcloud_processor`` does them.

- UnitBall (default): subtract the centroid (mean point), divide by the largest distance to it.
- BoundingBox: subtract the bounding-box centre, divide by the largest half-extent (isotropic).
- Identity: leave the shape alone.

The parameters come from the full cached cloud (30k points), not the per-item subsample, so one shape is
normalised the same way every time and its ground-truth mesh can be normalised identically.
"""
from __future__ import annotations

import numpy as np

NORMALIZATIONS = ("UnitBall", "BoundingBox", "Identity")


def normalization_params(points: np.ndarray, mode: str = "UnitBall"):
    """(center [3], scale) such that the normalised shape is (x - center) / scale."""
    points = np.asarray(points, np.float64)
    if mode == "UnitBall":
        center = points.mean(0)
        return center, float(np.linalg.norm(points - center, axis=1).max())
    if mode == "BoundingBox":
        lo, hi = points.min(0), points.max(0)
        return (lo + hi) / 2, float(((hi - lo) / 2).max())
    if mode == "Identity":
        return np.zeros(3), 1.0
    raise ValueError(f"normalization must be one of {NORMALIZATIONS}, got {mode!r}")


def augment(points, normals, rng, anisotropic_scaling=False, axis_rotation=False, random_flips=False):
    """Official AtlasNet augmentations, applied in that order; normals follow (inverse-transpose, renormalised).

    anisotropic_scaling: per-axis factors uniform in [0.75, 1.25]; axis_rotation: a uniform angle about the
    up axis (+Y here); random_flips: each of X and Z mirrored with probability 1/2 (Y, the up axis, never).
    """
    M = np.eye(3)
    if anisotropic_scaling:
        M = np.diag(rng.uniform(0.75, 1.25, 3)) @ M
    if axis_rotation:
        a = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(a), np.sin(a)
        M = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ M
    if random_flips:
        M = np.diag([rng.choice([-1.0, 1.0]), 1.0, rng.choice([-1.0, 1.0])]) @ M
    if np.array_equal(M, np.eye(3)):
        return points, normals
    points = points @ M.T
    if normals is not None:
        normals = normals @ np.linalg.inv(M)      # (M^-T n) as row vectors
        normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    return points.astype(np.float32), None if normals is None else normals.astype(np.float32)
