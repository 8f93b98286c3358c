"""Closed meshes by screened Poisson surface reconstruction (PSR), the paper's second meshing route.

Section 4.3: "We start by generating a surface at a high resolution [...]. We then shoot rays at the model from
infinity and obtain approximately 100000 points, together with their oriented normals, and then can use a standard
oriented cloud reconstruction algorithm such as PSR". The generated surface is a union of open, possibly overlapping
and self-intersecting patches, so it has no inside/outside and its triangle winding means nothing; the side a ray
came from is what orients a normal. First hits of rays from outside see only the outer skin, which is exactly what
PSR should close.

Section 5, "Points baseline + normals": the baseline's 2500 points are too sparse for PSR, so the paper adds "20
points in a small radius in the tangent plane around each point" (:func:`tangent_plane_augment`).

PSR is pymeshlab's ``generate_surface_reconstruction_screened_poisson`` (Kazhdan & Hoppe 2013). Its point cloud is
built from our vertices *and* vertex normals: pymeshlab's own normal estimation picks an arbitrary sign per
connected region, which PSR turns into inside-out or torn surfaces.

Arrays: ``V`` vertices (n x 3 float), ``F`` faces (m x 3 int), points / normals (N x 3 float).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.spatial

from . import checks
from .viz.rays import fibonacci_directions

__all__ = [
    "ray_shot_points",
    "poisson_reconstruct",
    "tangent_plane_augment",
    "psr_mesh_from_generated",
    "psr_mesh_from_points",
    "fibonacci_directions",
]

# Fewer points than this and PSR's octree is mostly empty: the "surface" is a few blobs, not a mesh to measure.
MIN_PSR_POINTS = 16


# --------------------------------------------------------------------------------------------------------------
# Ray shooting
# --------------------------------------------------------------------------------------------------------------


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))  # Haar-uniform (Mezzadri 2007)
    return q if np.linalg.det(q) > 0 else -q


def _orthonormal_frames(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane perpendicular to each unit row of ``d``."""
    helper = np.where(np.abs(d[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(d, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(d, t1)


@dataclass
class _Target:
    """What every round of :func:`ray_shot_points` shoots at: the mesh, its triangles' planes, its bounding sphere,
    and the views with their ray-plane frames."""

    mesh: object
    tri: np.ndarray
    plane_normals: np.ndarray
    length: np.ndarray  # twice each triangle's area: zero for a degenerate one
    center: np.ndarray
    radius: float
    views: np.ndarray
    t1: np.ndarray
    t2: np.ndarray


def _shoot(target: _Target, n_rays: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One round of ``n_rays`` parallel rays from random views: (hit points, normals facing the ray, directions)."""
    views, t1, t2, radius = target.views, target.t1, target.t2, target.radius
    view = rng.integers(0, len(views), n_rays)
    r = radius * np.sqrt(rng.random(n_rays))  # uniform in the disk
    a = 2.0 * math.pi * rng.random(n_rays)
    d = -views[view]
    origins = (
        target.center
        + 2.0 * radius * views[view]
        + (r * np.cos(a))[:, None] * t1[view]
        + (r * np.sin(a))[:, None] * t2[view]
    )
    # Triangle ids only (embree, float32 traversal); the hit point is recomputed in float64 on that
    # triangle's plane, which is more accurate than embree's t and handles degenerate faces explicitly.
    index_tri = target.mesh.ray.intersects_first(origins, d)
    ok = index_tri >= 0
    ray_ids, tri_ids = np.nonzero(ok)[0], index_tri[ok]
    n_f = target.plane_normals[tri_ids]
    denom = (d[ray_ids] * n_f).sum(1)
    # Degenerate (zero-area) faces have no plane; grazing hits have unstable positions and normals.
    good = (target.length[tri_ids] > 1e-20) & (np.abs(denom) > 1e-6)
    ray_ids, tri_ids, n_f, denom = ray_ids[good], tri_ids[good], n_f[good], denom[good]
    t = ((target.tri[tri_ids, 0] - origins[ray_ids]) * n_f).sum(1) / denom
    points = origins[ray_ids] + t[:, None] * d[ray_ids]
    return points, np.where((denom > 0)[:, None], -n_f, n_f), d[ray_ids]  # normals face the ray origin: n . d < 0


def ray_shot_points(
    V,
    F,
    n_points: int = 100_000,
    seed: int = 0,
    n_views: int = 162,
    return_directions: bool = False,
    max_rounds: int = 8,
):
    """Points and normals on the outer skin of a triangle soup, by first hits of parallel rays from afar.

    Args:
        V: vertices [n, 3] (any frame and units; the rays adapt to the bounding sphere).
        F: faces [m, 3] int; winding, duplicates and degenerate faces are allowed.
        n_points: the number of points wanted.
        seed: seeds the views' rotation, the rays and the subset kept.
        n_views: ray directions, on a Fibonacci sphere randomly rotated by ``seed``; the default 162 puts a view
            within ~10 degrees of any direction, enough to see into folds.
        return_directions: also return each point's unit ray direction.
        max_rounds: rounds of rays shot at most.

    Returns:
        (points [n_points, 3], normals [n_points, 3]) float64, plus the ray directions [n_points, 3] with
        ``return_directions``. Exactly ``n_points`` rows: rays are shot in rounds until enough hit, then a seeded
        random subset is kept; fewer only if ``max_rounds`` rounds at a hit rate below 5% could not find them.
        ValueError if the surface cannot be hit (e.g. every face degenerate).

    Each view shoots a bundle of parallel rays "from infinity": origins uniform in the disk that covers the shape's
    bounding sphere, on a plane outside it. Uniform lines hit a convex surface uniformly per unit area (Crofton), so
    the points are evenly spread where the surface is visible from outside, and missing where it is occluded (inside
    folds, the hidden side of overlapping patches) -- what PSR should ignore anyway.

    Normals are the hit triangle's plane normal, signed to face the ray's origin: winding is meaningless on
    generated patches, visibility is not. Needs embree (``embreex``), else a ``RuntimeError``.
    """
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    V, F = checks.mesh(V, F, "ray_shot_points: mesh", min_vertices=3)
    if n_points < 1 or n_views < 1:
        raise ValueError(f"ray_shot_points: n_points and n_views must be >= 1, got {n_points}, {n_views}")
    if not trimesh.ray.has_embree:
        # trimesh's pure-Python ray fallback is too slow for ~10^5 rays on a fine generated mesh: refuse it.
        raise RuntimeError("ray_shot_points needs embree ray casting: pip install embreex")
    rng = np.random.default_rng(seed)
    mesh = trimesh.Trimesh(V, F, process=False)  # process=False: keep duplicate / degenerate faces, indices stay
    tri = V[F]
    plane_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(plane_normals, axis=1)
    plane_normals /= np.maximum(length, 1e-300)[:, None]
    if not (length > 1e-20).any():
        raise ValueError("ray_shot_points: no ray hit the surface: every face is degenerate (zero area)")
    lo, hi = V.min(0), V.max(0)
    center = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo)) * 1.01 + 1e-9  # bounding sphere, a hair larger

    views = fibonacci_directions(n_views, _random_rotation(rng))
    target = _Target(mesh, tri, plane_normals, length, center, radius, views, *_orthonormal_frames(views))
    points, normals, directions = [], [], []
    have, shot, hits = 0, 0, 0
    for _ in range(max_rounds):
        # Size the round from the hit rate seen so far (optimistic 50% at first), plus 10% margin.
        rate = hits / shot if shot else 0.5
        n_rays = int(min(4 * n_points + 1000, (n_points - have) / max(rate, 0.05) * 1.1 + 100))
        p, n, d = _shoot(target, n_rays, rng)
        points.append(p)
        normals.append(n)
        directions.append(d)
        shot += n_rays
        hits += len(p)
        have += len(p)
        if have >= n_points:
            break
    if have == 0:
        raise ValueError("ray_shot_points: no ray hit the surface (are all faces degenerate?)")
    points, normals, directions = (np.concatenate(x) for x in (points, normals, directions))
    if have > n_points:
        keep = np.sort(rng.choice(have, n_points, replace=False))
        points, normals, directions = points[keep], normals[keep], directions[keep]
    return (points, normals, directions) if return_directions else (points, normals)


# --------------------------------------------------------------------------------------------------------------
# Poisson reconstruction
# --------------------------------------------------------------------------------------------------------------


def poisson_reconstruct(
    points, normals, depth: int = 8, samples_per_node: float = 1.5, point_weight: float = 4.0, threads: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Screened PSR of an oriented point cloud: (V [n, 3] float64, F [m, 3] int64), watertight in general.

    Args:
        points: [N, 3] float, at least ``MIN_PSR_POINTS`` of them.
        normals: [N, 3], oriented (outward); any non-zero length.
        depth: the octree depth: a grid of 2^depth over ~1.1x the bounding box (8 gives ~0.01 resolution on a shape
            in the unit ball).
        samples_per_node, point_weight: PSR's own parameters (pymeshlab's defaults).
        threads: PSR's OpenMP threads.

    The output is in the points' frame, its faces wound so that their normals agree with the input normals (outward
    normals in, outward faces out). Deterministic: PSR draws no random numbers. ValueError when PSR gives no face.

    ``threads`` defaults to 1: pymeshlab's OpenMP PSR slows down badly when another process holds a core, since its
    threads spin at barriers.
    """
    # imported here, not at the top: pymeshlab is slow to import, and loaded when Poisson runs
    import pymeshlab

    points = checks.points(points, "poisson_reconstruct: points", min_count=MIN_PSR_POINTS)
    normals = checks.normals(normals, len(points), "poisson_reconstruct: normals")
    if depth < 1:
        raise ValueError(f"poisson_reconstruct: depth must be >= 1, got {depth}")
    ms = pymeshlab.MeshSet()
    # Vertices + our vertex normals: pymeshlab then has no reason to estimate (and mis-sign) normals itself.
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=points, v_normals_matrix=normals))
    ms.generate_surface_reconstruction_screened_poisson(
        depth=int(depth),
        samplespernode=float(samples_per_node),
        pointweight=float(point_weight),
        preclean=False,
        threads=int(threads),
    )
    out = ms.current_mesh()
    V, F = out.vertex_matrix().astype(np.float64), out.face_matrix().astype(np.int64)
    if len(F) == 0:
        raise ValueError("poisson_reconstruct: PSR produced an empty mesh (points too sparse for this depth?)")
    return V, F


def tangent_plane_augment(
    points, normals, k: int = 20, radius: float | None = None, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's densification for the Points baseline + normals: ``k`` extra points per point, uniform in the
    disk of ``radius`` around it in its tangent plane, each with the same normal.

    Args:
        points: [N, 3] float.
        normals: [N, 3], one per point (any non-zero length).
        k: extra points per point (the paper: 20).
        radius: the disks' radius, in the points' units; None (default): half the median distance from a point to
            its nearest neighbour, so the disks of neighbouring points barely overlap (the paper says only "a small
            radius").
        seed: seeds the offsets.

    Returns:
        (points, normals), float64 [N*(k+1), 3] each: the original N points followed by the N*k new ones (21x with
        the paper's k=20), normals unit length.
    """
    points = checks.points(points, "tangent_plane_augment: points", min_count=2 if radius is None else 1)
    normals = checks.normals(normals, len(points), "tangent_plane_augment: normals")
    if k < 0:
        raise ValueError(f"tangent_plane_augment: k must be >= 0, got {k}")
    if radius is None:
        dist, _ = scipy.spatial.cKDTree(points).query(points, k=2)
        radius = 0.5 * float(np.median(dist[:, 1]))
    if not (radius >= 0 and math.isfinite(radius)):
        raise ValueError(f"tangent_plane_augment: radius must be finite and >= 0, got {radius}")
    rng = np.random.default_rng(seed)
    n = len(points)
    t1, t2 = _orthonormal_frames(normals)
    r = radius * np.sqrt(rng.random((n, k)))  # sqrt: uniform over the disk's area, not crowded at its centre
    a = 2.0 * math.pi * rng.random((n, k))
    offsets = (r * np.cos(a))[..., None] * t1[:, None] + (r * np.sin(a))[..., None] * t2[:, None]  # [N, k, 3]
    new = (points[:, None] + offsets).reshape(-1, 3)
    return np.concatenate([points, new]), np.concatenate([normals, np.repeat(normals, k, axis=0)])


def psr_mesh_from_generated(
    V, F, n_points: int = 100_000, seed: int = 0, n_views: int = 162, depth: int = 8, **psr_kwargs
) -> tuple[np.ndarray, np.ndarray]:
    """Section 4.3's closed mesh from a generated (grid) mesh V [n, 3], F [m, 3]: :func:`ray_shot_points` (``n_points``
    points from ``n_views`` views, seeded by ``seed``) then :func:`poisson_reconstruct` at ``depth`` with
    ``psr_kwargs``. Returns (V [n', 3] float64, F [m', 3] int64), in the input's frame."""
    points, normals = ray_shot_points(V, F, n_points=n_points, seed=seed, n_views=n_views)
    return poisson_reconstruct(points, normals, depth=depth, **psr_kwargs)


def psr_mesh_from_points(
    points,
    normals,
    augment: bool = True,
    k: int = 20,
    radius: float | None = None,
    seed: int = 0,
    depth: int = 8,
    **psr_kwargs,
) -> tuple[np.ndarray, np.ndarray]:
    """The "Points baseline + normals" route: an oriented cloud, points [N, 3] and normals [N, 3] of any non-zero
    length, densified by :func:`tangent_plane_augment` (``k``, ``radius``, ``seed``) unless ``augment=False``, then
    :func:`poisson_reconstruct` at ``depth`` with ``psr_kwargs``. Returns (V [n, 3] float64, F [m, 3] int64)."""
    if augment:
        points, normals = tangent_plane_augment(points, normals, k=k, radius=radius, seed=seed)
    return poisson_reconstruct(points, normals, depth=depth, **psr_kwargs)
