"""Evaluation criteria of the paper (section 5 and Table 1): Chamfer x10^3, F-score, Metro, ICP, oracles.

Chamfer ("CD") follows losses.py: squared Euclidean distances, mean over each set, summed over the two
directions, reported multiplied by 10^3 -- on 2500 points for auto-encoding (Table 1), on 1024 points after a
similarity ICP for single-view reconstruction (Table 3).

Metro is "the average Euclidean distance between the two meshes" (section 5), measured by dense random sampling
of each surface and the exact point-to-surface distance to the other one (the METRO algorithm of Cignoni et al.
1998; the distances from libigl's AABB tree). The paper reports it multiplied by 10.

The oracle rows of Table 1 reconstruct the ground truth itself with PSR from 2500 of its points ("Oracle 2500
pts") or all of them ("Oracle 125K pts"): :func:`oracle_psr`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.spatial
import torch

from . import checks
from .losses import chamfer_distance, fscore
from .poisson import poisson_reconstruct, tangent_plane_augment

__all__ = [
    "chamfer_x1e3",
    "fscore_at",
    "MetroResult",
    "metro_distance",
    "icp_similarity",
    "oracle_psr",
    "subsample",
    "log_area_ratio",
    "patch_overlap",
]


# --------------------------------------------------------------------------------------------------------------
# Point-set criteria
# --------------------------------------------------------------------------------------------------------------


def subsample(points, n_points: int, seed: int = 0) -> np.ndarray:
    """``n_points`` distinct rows of ``points`` [N, 3], drawn uniformly at random with ``seed``, in their original
    order: float64 [n_points, 3]. Asking for more than N is a ``ValueError``."""
    points = checks.points(points, "subsample: points")
    if n_points > len(points):
        raise ValueError(f"subsample: asked for {n_points} points out of {len(points)}")
    idx = np.random.default_rng(seed).choice(len(points), n_points, replace=False)
    return points[np.sort(idx)]


def _point_batch(points, name: str) -> tuple[torch.Tensor, bool]:
    """[N, 3] or [B, N, 3] (numpy or torch) -> float64 tensor [B, N, 3], and whether the input had a batch axis."""
    t = torch.from_numpy(checks.points(points, name, batch=True))
    return (t, True) if t.dim() == 3 else (t[None], False)


def _pair(pred, gt, n_points: int | None, seed: int):
    x, batched = _point_batch(pred, "pred")
    y, batched_y = _point_batch(gt, "gt")
    if batched != batched_y or x.shape[0] != y.shape[0]:
        raise ValueError(
            f"pred and gt must both be [N, 3] or both [B, *, 3] with the same B, got shapes "
            f"{tuple(x.shape) if batched else tuple(x.shape[1:])} and "
            f"{tuple(y.shape) if batched_y else tuple(y.shape[1:])}"
        )
    if n_points is not None:
        for name, t in (("pred", x), ("gt", y)):
            if t.shape[1] < n_points:
                raise ValueError(f"{name} has {t.shape[1]} points, fewer than n_points={n_points}")
        # Independent draws per set and per shape, one seeded stream: reproducible and unbiased.
        rng = np.random.default_rng(seed)
        pick = lambda t: torch.stack([s[torch.from_numpy(rng.choice(len(s), n_points, replace=False))] for s in t])
        x, y = pick(x), pick(y)
    return x, y, batched


def chamfer_x1e3(pred_points, gt_points, n_points: int | None = None, seed: int = 0):
    """Chamfer distance x 10^3 in the paper's convention (squared, mean both ways, summed), computed in float64.

    Args:
        pred_points: generated points [N, 3], or a batch [B, N, 3]; numpy or torch.
        gt_points: ground-truth points [M, 3], or [B, M, 3] with the same B; in the same frame and units.
        n_points: first draw that many points of each set at random (e.g. 2500, Table 1; 1024, Table 3); None:
            every point.
        seed: seeds that draw.

    Returns:
        A float for one pair, a numpy array [B] for a batch.
    """
    x, y, batched = _pair(pred_points, gt_points, n_points, seed)
    cd = 1e3 * chamfer_distance(x, y).loss.cpu().numpy()
    return cd if batched else float(cd[0])


def fscore_at(pred_points, gt_points, threshold: float = 0.001, n_points: int | None = None, seed: int = 0):
    """F-score in [0, 1] with :func:`losses.fscore`'s convention: a point matches if its *squared* distance to the
    other set is below ``threshold`` (0.001 ~ a radius of 0.032). Arguments and the result's shape (a float, or
    [B]) as :func:`chamfer_x1e3`.
    """
    x, y, batched = _pair(pred_points, gt_points, n_points, seed)
    r = chamfer_distance(x, y)
    f = fscore(r.dist_xy, r.dist_yx, threshold).cpu().numpy()
    return f if batched else float(f[0])


# --------------------------------------------------------------------------------------------------------------
# Metro
# --------------------------------------------------------------------------------------------------------------


class MetroResult(NamedTuple):
    """What :func:`metro_distance` returns: Euclidean distances in the meshes' units, 1 = mesh 1, 2 = mesh 2."""

    mean: float  # symmetric mean: (mean_12 + mean_21) / 2 -- the paper's "average Euclidean distance"
    max: float  # symmetric Hausdorff: max(max_12, max_21) -- what the official code parses from METRO
    mean_12: float  # mean distance from samples of mesh 1 to mesh 2
    mean_21: float  # mean distance from samples of mesh 2 to mesh 1
    max_12: float  # largest distance from a sample of mesh 1 to mesh 2
    max_21: float  # largest distance from a sample of mesh 2 to mesh 1


def metro_distance(V1, F1, V2, F2, n_samples: int = 100_000, seed: int = 0) -> MetroResult:
    """Metro distance between two triangle meshes, both ways, from ``n_samples`` area-uniform samples of each.

    Args:
        V1, F1: mesh 1, vertices [n1, 3] and faces [m1, 3] (e.g. the generated one).
        V2, F2: mesh 2 (e.g. the ground truth), in the same frame and units.
        n_samples: samples drawn on each surface.
        seed: seeds the samples.

    Returns:
        :class:`MetroResult`. ``mean`` is the mean of the two directional mean distances (METRO prints one mean per
        direction and the paper reports a single "average Euclidean distance"; with equal sample counts this is
        also the mean over all 2 x n_samples samples). ``max`` is the symmetric Hausdorff distance
        max(max_12, max_21). Euclidean (not squared) distances, in the meshes' units; Tables 1-2 print 10 x ``mean``.

    The samples are drawn here (trimesh, seeded); each one's distance to the other mesh is libigl's exact
    point-to-triangle distance in float64 (``igl.point_mesh_squared_distance``, an AABB tree). Not pymeshlab's
    ``get_hausdorff_distance``: it overestimates the distance to grid meshes of many patches (where libigl and
    trimesh's independent ``closest_point`` agree), and needs care not to sample only vertices nor drop far samples.
    """
    # imported here, not at the top: libigl is slow to import, and loaded on first use
    import igl

    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    V1, F1 = checks.mesh(V1, F1, "metro_distance: mesh 1", min_vertices=3)
    V2, F2 = checks.mesh(V2, F2, "metro_distance: mesh 2", min_vertices=3)
    if n_samples < 1:
        raise ValueError(f"metro_distance: n_samples must be >= 1, got {n_samples}")
    rng = np.random.default_rng(seed)
    meshes = [
        (np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64))
        for V, F in ((V1, F1), (V2, F2))
    ]
    samples = []
    for i, (V, F) in enumerate(meshes, start=1):
        mesh = trimesh.Trimesh(V, F, process=False)
        if not mesh.area > 0:
            raise ValueError(f"metro_distance: mesh {i} has zero surface area, nothing to sample")
        samples.append(np.asarray(trimesh.sample.sample_surface(mesh, n_samples, seed=rng)[0], dtype=np.float64))
    stats = []
    for points, (V, F) in ((samples[0], meshes[1]), (samples[1], meshes[0])):
        d = np.sqrt(np.asarray(igl.point_mesh_squared_distance(points, V, F)[0], dtype=np.float64))
        stats.append((float(d.mean()), float(d.max())))
    (mean_12, max_12), (mean_21, max_21) = stats
    return MetroResult(0.5 * (mean_12 + mean_21), max(max_12, max_21), mean_12, mean_21, max_12, max_21)


# --------------------------------------------------------------------------------------------------------------
# ICP with a similarity transform (single-view evaluation)
# --------------------------------------------------------------------------------------------------------------


def _umeyama(src: np.ndarray, dst: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The 4x4 similarity (s R, t), det R = +1, minimising sum_i w_i |s R src_i + t - dst_i|^2 (Umeyama 1991).

    Written out because trimesh.registration.procrustes takes the scale as the ratio of the two sets' spreads, which
    is the least-squares scale only for exact correspondences -- not for ICP's nearest-neighbour pairs.
    """
    w = weights / weights.sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = src - mu_s, dst - mu_d
    cov = (xd * w[:, None]).T @ xs  # sum_i w_i xd_i xs_i^T
    U, S, Vt = np.linalg.svd(cov)
    D = np.ones(3)
    D[2] = np.sign(np.linalg.det(U @ Vt)) or 1.0  # exclude reflections
    R = U @ np.diag(D) @ Vt
    var_s = (w * (xs * xs).sum(1)).sum()
    scale = float((S * D).sum() / var_s) if var_s > 0 else 1.0
    M = np.eye(4)
    M[:3, :3] = scale * R
    M[:3, 3] = mu_d - scale * R @ mu_s
    return M


def icp_similarity(
    source_points,
    target_points,
    initial: np.ndarray | None = None,
    max_iterations: int = 100,
    tolerance: float = 1e-12,
    symmetric: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Align ``source_points`` [N, 3] to ``target_points`` [M, 3] by ICP over similarity transforms.

    Args:
        source_points: the points moved [N, 3] (e.g. a prediction), at least 3.
        target_points: the points aligned to [M, 3] (e.g. the ground truth), at least 3.
        initial: a 4x4 similarity to start from (a rough pose); None: the identity. Like any ICP it is local.
        max_iterations: ICP steps at most.
        tolerance: stop when the mean squared pair distance improves by less than this.
        symmetric: pair both ways (below); False: one-way pairing.

    Returns:
        (aligned source [N, 3] float64, 4x4 matrix M with aligned = (M @ [p, 1])[:3]). Deterministic.

    The paper (section 5.2, single-view) runs ICP (Besl & McKay) "to optimize a similarity transform" -- rotation,
    translation and one uniform scale -- between a prediction and the ground-truth cloud before Chamfer. Each step
    pairs points with their nearest neighbours (k-d trees) and solves the best similarity for those pairs in closed
    form (Umeyama 1991, reflections excluded: a mirror image is no similarity).

    ``symmetric=True`` (default) pairs every source point with its nearest target point *and* every target point
    with its nearest source point, so each step decreases the symmetric Chamfer distance that is measured next.
    Classic one-way pairing (``symmetric=False``, as trimesh.registration.icp) lets the scale collapse: shrinking the
    source onto part of the target lowers the one-way cost.
    """
    a0 = checks.points(source_points, "icp_similarity: source_points", min_count=3)
    b = checks.points(target_points, "icp_similarity: target_points", min_count=3)
    M = np.eye(4) if initial is None else np.asarray(initial, dtype=np.float64)
    if M.shape != (4, 4) or not np.isfinite(M).all():
        raise ValueError(f"icp_similarity: initial must be a finite 4x4 matrix, got shape {M.shape}")
    if max_iterations < 1:
        raise ValueError(f"icp_similarity: max_iterations must be >= 1, got {max_iterations}")
    b_tree = scipy.spatial.cKDTree(b)
    previous = np.inf
    for _ in range(max_iterations):
        a = a0 @ M[:3, :3].T + M[:3, 3]
        _, ab = b_tree.query(a, k=1)
        src, dst = a, b[ab]
        weights = np.full(len(a), 1.0 / len(a))
        if symmetric:
            _, ba = scipy.spatial.cKDTree(a).query(b, k=1)
            # Equal total weight per direction, as in the Chamfer mean-both-ways.
            src, dst = np.concatenate([a, a[ba]]), np.concatenate([b[ab], b])
            weights = np.concatenate([0.5 * weights, np.full(len(b), 0.5 / len(b))])
        cost = float(weights @ ((src - dst) ** 2).sum(1)) / weights.sum()  # of the pairs, before this step
        if previous - cost < tolerance:
            break
        previous = cost
        M = _umeyama(src, dst, weights) @ M
    return a0 @ M[:3, :3].T + M[:3, 3], M


# --------------------------------------------------------------------------------------------------------------
# Table 1 oracles
# --------------------------------------------------------------------------------------------------------------


def oracle_psr(
    gt_points,
    gt_normals,
    n_points: int | None = 2500,
    seed: int = 0,
    depth: int = 8,
    augment: bool = False,
    **psr_kwargs,
) -> tuple[np.ndarray, np.ndarray]:
    """PSR of the ground truth's own oriented points: Table 1's "Oracle 2500 pts" or "Oracle 125K pts".

    Args:
        gt_points: the ground truth's points [N, 3].
        gt_normals: their normals [N, 3], oriented outward (any non-zero length).
        n_points: draw this many of them at random with ``seed`` (2500: "Oracle 2500 pts"); None, or at least N:
            every point ("Oracle 125K pts").
        seed: seeds the draw (and, ``seed + 1``, the densification).
        depth: PSR's octree depth (:func:`poisson.poisson_reconstruct`, as the other ``psr_kwargs``).
        augment: apply the baseline's tangent-plane densification first; the paper does not say it was used for
            the oracles, so it is off by default.

    Returns:
        (V [n, 3] float64, F [m, 3] int64) in the points' frame, to compare with the ground-truth mesh by
        :func:`metro_distance`.
    """
    points = checks.points(gt_points, "oracle_psr: gt_points")
    normals = checks.normals(gt_normals, len(points), "oracle_psr: gt_normals")
    if n_points is not None and n_points < len(points):
        if n_points < 1:
            raise ValueError(f"oracle_psr: n_points must be >= 1 or None, got {n_points}")
        idx = np.sort(np.random.default_rng(seed).choice(len(points), n_points, replace=False))
        points, normals = points[idx], normals[idx]
    if augment:
        points, normals = tangent_plane_augment(points, normals, seed=seed + 1)
    return poisson_reconstruct(points, normals, depth=depth, **psr_kwargs)


# --------------------------------------------------------------------------------------------------------------
# The paper's first limitation: area distortion of the propagated grid
# --------------------------------------------------------------------------------------------------------------


def log_area_ratio(V, F, patch_ids) -> np.ndarray:
    """Per face [m] float64: log2 of its 3D area over the mean 3D area of its patch's faces.

    Args:
        V: vertices [n, 3] of a grid-propagated mesh (``AtlasNet.generate_mesh``).
        F: its faces [m, 3].
        patch_ids: the patch of each vertex [n], non-negative ints; a face belongs to the patch of its first vertex
            (grid faces never cross patches).

    The template grid's triangles all have one area in the unit square, so the spread of these values is the area
    distortion of the learned map, which the paper's supplementary material names as the limitation of one patch
    stretched over a whole object: 0 for every face of a patch mapped without changing relative areas (a uniform
    scale included), +1 for a face twice its patch's mean. ``parameterization.distortion`` measures distortion per
    triangle against the UV map instead.
    """
    V, F = checks.mesh(V, F, "log_area_ratio")
    ids = np.asarray(patch_ids)
    if ids.shape != (len(V),) or not np.issubdtype(ids.dtype, np.integer) or (ids < 0).any():
        raise checks.InputError(
            f"log_area_ratio: patch_ids must be [{len(V)}] non-negative integers (one per "
            f"vertex), got shape {list(ids.shape)}, dtype {ids.dtype}"
        )
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    face_patch = ids[F[:, 0]]
    mean = np.bincount(face_patch, area) / np.maximum(np.bincount(face_patch), 1)
    # A face squashed to zero area (the decoder can collapse one) would give -inf: floor it at 1e-12 (2^-40).
    return np.log2(np.maximum(area, 1e-12) / np.maximum(mean[face_patch], 1e-12))


# --------------------------------------------------------------------------------------------------------------
# The paper's second limitation: overlapping patches
# --------------------------------------------------------------------------------------------------------------


def patch_overlap(points, patch_ids, uv, radius: float, margin: float = 0.1) -> np.ndarray:
    """Per generated point, a bool [N]: True where it lies within ``radius`` of the *interior* of another patch.

    Args:
        points: generated points [N, 3] (e.g. ``AtlasMesh.vertices``).
        patch_ids: the patch of each point [N], ints.
        uv: the template coordinate of each point [N, 2], in [0, 1]^2.
        radius: in the points' units. The test is against the other patch's *samples*, so it should be about the
            grid spacing: a point lying on a regularly sampled patch is within spacing/sqrt(2) of one of its samples.
        margin: the width of a patch's border in uv; a sample counts as interior in [margin, 1 - margin]^2.

    Neighbouring patches always meet along their borders, so touching is no overlap; a point of patch k that sits
    on patch j away from j's border means two patches cover the same piece of surface -- the redundancy the paper's
    supplementary material names as a limitation of many patches.
    """
    p = checks.points(points, "patch_overlap: points")
    ids = np.asarray(patch_ids)
    uv = np.asarray(uv, dtype=np.float64)
    if ids.shape != (len(p),) or uv.shape != (len(p), 2):
        raise ValueError(
            f"patch_overlap: expected patch_ids [{len(p)}] and uv [{len(p)}, 2], got shapes {ids.shape} and {uv.shape}"
        )
    if not radius > 0:
        raise ValueError(f"patch_overlap: radius must be > 0, got {radius}")
    interior = np.all((uv >= margin) & (uv <= 1 - margin), axis=1)
    out = np.zeros(len(p), dtype=bool)
    for k in np.unique(ids):
        others = (ids != k) & interior
        if not others.any():
            continue
        mine = ids == k
        dist, _ = scipy.spatial.cKDTree(p[others]).query(p[mine], k=1, distance_upper_bound=radius)
        out[mine] = np.isfinite(dist)
    return out
