"""Rays on a triangle mesh: where they come from (:func:`fibonacci_directions`) and what they hit first
(:func:`first_hits`, trimesh + embree) -- shared by the renderer (:mod:`.raycast`), the virtual scanner
(:mod:`atlasnet_lib.data.scanner`) and the Poisson route's ray shooting (:mod:`atlasnet_lib.poisson`)."""

from __future__ import annotations

import math

import numpy as np

# The turn between successive points about the pole, as each user first wrote it (so their numbers stay bit for
# bit): the golden angle 2*pi/phi^2 about +Z; about +Y, 2*pi*phi (phi the golden ratio) from x towards z. Their sum
# at step i is 4*pi*i, whole turns at the half-integer i: both turn right-handed by the golden angle, one spiral.
GOLDEN_TURN = {"z": math.pi * (3.0 - math.sqrt(5.0)), "y": np.pi * (1 + 5**0.5)}


def fibonacci_directions(n: int, rotation: np.ndarray | None = None, *, pole: str = "z") -> np.ndarray:
    """``n`` near-uniform unit vectors [n, 3] on a Fibonacci sphere: heights evenly spaced from +1 to -1 along the
    ``pole`` axis, successive points a golden turn apart about it, so no direction is favoured; optionally rotated
    by a 3x3 matrix.

    ``pole="z"`` is the Poisson route's (its views are then randomly rotated), ``pole="y"`` the virtual scanner's
    (the up axis: its 32 directions made the cached point clouds). The two are one spiral about different axes --
    pole "y" is pole "z" turned by x -> x, y -> -z, z -> y -- but they differ in the last bits, so each keeps its own.
    """
    if n < 1:
        raise ValueError(f"fibonacci_directions: n must be >= 1, got {n}")
    if pole not in GOLDEN_TURN:
        raise ValueError(f"fibonacci_directions: pole must be one of {sorted(GOLDEN_TURN)}, got {pole!r}")
    i = np.arange(n) + 0.5
    h = 1.0 - 2.0 * i / n
    r = np.sqrt(np.clip(1.0 - h * h, 0.0, None))
    turn = GOLDEN_TURN[pole] * i
    across, along = r * np.cos(turn), r * np.sin(turn)
    d = np.stack([across, along, h] if pole == "z" else [across, h, along], axis=1)
    return d if rotation is None else d @ rotation.T


def as_trimesh(V, F):
    """``trimesh.Trimesh`` of (V, F) as given: float64 vertices, int64 faces, no processing (no vertex merged or
    face dropped, so indices stay valid)."""
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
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
