"""Chamfer distance and F-score, exact, in the paper's convention.

Convention (paper eq. 2 and the official code): *squared* Euclidean distances, averaged over each point set
and summed over the two directions::

    CD(X, Y) = mean_x min_y |x - y|^2  +  mean_y min_x |x - y|^2

The nearest neighbours are found without building the B x N x M distance matrix (a k-d tree on CPU, chunked brute
force on GPU); the distances are then recomputed by gathering the neighbours, so autograd sees only
``((x - y[idx])**2).sum(-1)``. The gradient is the same as the brute-force one because the argmin is locally
constant: only the selected pair contributes, exactly as in the official CUDA kernel.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.spatial
import torch

__all__ = ["ChamferResult", "chamfer_distance", "chamfer_bruteforce", "nearest_neighbours", "fscore"]


class ChamferResult(NamedTuple):
    """What :func:`chamfer_distance` returns: the per-shape loss, the squared distances each way and the indices of
    the nearest neighbours (x [B, N, D], y [B, M, D])."""

    loss: torch.Tensor  # [B] per-shape Chamfer distance (mean both ways, squared)
    dist_xy: torch.Tensor  # [B, N] squared distance from each x to its nearest y
    dist_yx: torch.Tensor  # [B, M] squared distance from each y to its nearest x
    idx_xy: torch.Tensor  # [B, N] int64 index into y of the nearest neighbour of each x
    idx_yx: torch.Tensor  # [B, M] int64 index into x of the nearest neighbour of each y


def _check_point_sets(x: torch.Tensor, y: torch.Tensor) -> None:
    if not (isinstance(x, torch.Tensor) and isinstance(y, torch.Tensor)):
        raise TypeError(f"chamfer_distance expects torch tensors, got {type(x).__name__} and {type(y).__name__}")
    if x.dim() != 3 or y.dim() != 3:
        raise ValueError(
            f"chamfer_distance expects [B, N, D] and [B, M, D] tensors, got shapes "
            f"{tuple(x.shape)} and {tuple(y.shape)}"
        )
    if x.shape[0] != y.shape[0] or x.shape[2] != y.shape[2]:
        raise ValueError(
            f"chamfer_distance: batch size and point dimension must agree, got shapes "
            f"{tuple(x.shape)} and {tuple(y.shape)}"
        )
    if x.shape[1] == 0 or y.shape[1] == 0:
        raise ValueError(f"chamfer_distance: empty point set (shapes {tuple(x.shape)} and {tuple(y.shape)})")
    if not (x.is_floating_point() and y.is_floating_point()):
        raise TypeError(f"chamfer_distance expects floating point tensors, got {x.dtype} and {y.dtype}")
    if x.device != y.device:
        raise ValueError(f"chamfer_distance: tensors on different devices ({x.device} and {y.device})")


def _stack_batch(points: np.ndarray, spacing: float) -> np.ndarray:
    """[B, N, D] -> [B*N, D+1]: an extra coordinate b*spacing keeps every shape in its own slab, so one tree
    serves the whole batch and a neighbour is never found in another shape (spacing > any in-shape distance)."""
    b, n, d = points.shape
    out = np.empty((b * n, d + 1), dtype=np.float64)
    out[:, :d] = points.reshape(b * n, d)
    out[:, d] = np.repeat(np.arange(b, dtype=np.float64) * spacing, n)
    return out


# Below this many query points one thread answers faster than several: scipy starts its worker threads per query.
_THREADED_QUERY = 4096


def _query_workers(workers: int | None, n_queries: int) -> int:
    """cKDTree's ``workers``: as given, or (None) one thread for a small query and torch's thread count otherwise --
    so a process limited to one thread does not start a thread per core for every query, while a process given
    every core uses them on large batches."""
    if workers is not None:
        return workers
    return 1 if n_queries < _THREADED_QUERY else torch.get_num_threads()


def _nn_kdtree(x: torch.Tensor, y: torch.Tensor, workers: int | None) -> tuple[torch.Tensor, torch.Tensor]:
    xn = x.detach().cpu().double().numpy()
    yn = y.detach().cpu().double().numpy()
    if not (np.isfinite(xn).all() and np.isfinite(yn).all()):
        raise ValueError("chamfer_distance: point sets contain NaN or Inf")
    b, n, _ = xn.shape
    m = yn.shape[1]
    lo = np.minimum(xn.min(axis=(0, 1)), yn.min(axis=(0, 1)))
    hi = np.maximum(xn.max(axis=(0, 1)), yn.max(axis=(0, 1)))
    spacing = 4.0 * float(np.linalg.norm(hi - lo)) + 1.0
    xs, ys = _stack_batch(xn, spacing), _stack_batch(yn, spacing)
    # balanced_tree=False builds with the sliding midpoint rule instead of median splits: a cheaper build, and
    # queries as good on these point sets.
    _, idx_xy = scipy.spatial.cKDTree(ys, balanced_tree=False, compact_nodes=False).query(
        xs, k=1, workers=_query_workers(workers, len(xs))
    )
    _, idx_yx = scipy.spatial.cKDTree(xs, balanced_tree=False, compact_nodes=False).query(
        ys, k=1, workers=_query_workers(workers, len(ys))
    )
    # Flat indices -> per-shape indices.
    idx_xy = idx_xy.reshape(b, n) - (np.arange(b) * m)[:, None]
    idx_yx = idx_yx.reshape(b, m) - (np.arange(b) * n)[:, None]
    return (torch.from_numpy(idx_xy).to(x.device), torch.from_numpy(idx_yx).to(x.device))


def _nn_chunked(x: torch.Tensor, y: torch.Tensor, chunk: int) -> torch.Tensor:
    """Index of the nearest y for every x by brute force over chunks of x: memory B*chunk*M, any device."""
    idx = torch.empty(x.shape[:2], dtype=torch.long, device=x.device)
    with torch.no_grad():
        # float64 where the device has it: the expanded form cancels badly in float32 for close points.
        dtype = torch.float64 if x.device.type == "cpu" else x.dtype
        xd, yd = x.to(dtype), y.to(dtype)
        yy = (yd * yd).sum(-1)  # [B, M]
        for start in range(0, x.shape[1], chunk):
            xc = xd[:, start : start + chunk]
            d = (xc * xc).sum(-1, keepdim=True) + yy[:, None, :] - 2.0 * torch.bmm(xc, yd.transpose(1, 2))
            idx[:, start : start + chunk] = d.argmin(dim=2)
    return idx


def nearest_neighbours(
    x: torch.Tensor, y: torch.Tensor, method: str = "auto", chunk: int = 1024, workers: int | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact nearest-neighbour indices both ways, without gradients.

    Args:
        x: FloatTensor of shape (B, N, D), the first batch of point sets.
        y: FloatTensor of shape (B, M, D), on the same device.
        method: "kdtree" (scipy cKDTree, on the CPU in float64), "chunked" (brute force in chunks of ``chunk`` rows,
            on the tensors' device; for GPUs), or "auto" (kdtree for CPU tensors, chunked otherwise).
        chunk: rows of x per brute-force block ("chunked"): memory B * chunk * M.
        workers: the k-d tree's query threads (None: torch's thread count, one for small queries).

    Returns:
        (idx_xy, idx_yx): LongTensors of shape (B, N) indexing y and (B, M) indexing x, on the tensors' device. On
        exact ties either minimiser may be returned; the distance is the same. NaN or Inf is a ``ValueError``.
    """
    _check_point_sets(x, y)
    if method == "auto":
        method = "kdtree" if x.device.type == "cpu" else "chunked"
    if method == "kdtree":
        return _nn_kdtree(x, y, workers)
    if method == "chunked":
        if not (torch.isfinite(x).all() and torch.isfinite(y).all()):
            raise ValueError("chamfer_distance: point sets contain NaN or Inf")
        return _nn_chunked(x, y, chunk), _nn_chunked(y, x, chunk)
    raise ValueError(f"chamfer_distance: unknown method {method!r} (expected 'auto', 'kdtree' or 'chunked')")


def _gather(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    return torch.gather(points, 1, idx.unsqueeze(-1).expand(-1, -1, points.shape[-1]))


def chamfer_distance(
    x: torch.Tensor, y: torch.Tensor, method: str = "auto", chunk: int = 1024, workers: int | None = None
) -> ChamferResult:
    """Exact Chamfer distance between two batches of point sets, in the paper's convention (module docstring).

    Args:
        x: FloatTensor of shape (B, N, D), any D (3 for points, 6 with normals).
        y: FloatTensor of shape (B, M, D), on the same device.
        method, chunk, workers: how the nearest neighbours are found, as :func:`nearest_neighbours`.

    Returns:
        :class:`ChamferResult`: ``loss`` [B], the per-shape distance (take ``.mean()`` for a training loss); the
        squared distances each way, ``dist_xy`` [B, N] and ``dist_yx`` [B, M]; the nearest-neighbour indices
        ``idx_xy`` [B, N] and ``idx_yx`` [B, M]. Distances in the inputs' dtype and squared units, differentiable in x
        and y.
    """
    idx_xy, idx_yx = nearest_neighbours(x, y, method=method, chunk=chunk, workers=workers)
    dist_xy = ((x - _gather(y, idx_xy)) ** 2).sum(-1)
    dist_yx = ((y - _gather(x, idx_yx)) ** 2).sum(-1)
    return ChamferResult(dist_xy.mean(1) + dist_yx.mean(1), dist_xy, dist_yx, idx_xy, idx_yx)


def chamfer_bruteforce(x: torch.Tensor, y: torch.Tensor, dtype: torch.dtype | None = torch.float64) -> ChamferResult:
    """Reference Chamfer distance by the official algorithm, |x|^2 + |y|^2 - 2 x y^T over the full B x N x M matrix.

    x [B, N, D] and y [B, M, D] as :func:`chamfer_distance`, and the same :class:`ChamferResult`, computed in
    ``dtype``. ``dtype=float64`` (default) is the accurate reference the tests use; ``dtype=None`` keeps the input
    dtype, which is how the official code runs it (float32) -- the Chamfer benchmark's baseline. Memory B * N * M.
    """
    _check_point_sets(x, y)
    xd, yd = (x, y) if dtype is None else (x.to(dtype), y.to(dtype))
    xx = (xd * xd).sum(-1)
    yy = (yd * yd).sum(-1)
    p = xx[:, :, None] + yy[:, None, :] - 2.0 * torch.bmm(xd, yd.transpose(1, 2))
    dist_xy, idx_xy = p.min(2)
    dist_yx, idx_yx = p.min(1)
    return ChamferResult(dist_xy.mean(1) + dist_yx.mean(1), dist_xy, dist_yx, idx_xy, idx_yx)


def fscore(dist_xy: torch.Tensor, dist_yx: torch.Tensor, threshold: float = 0.001) -> torch.Tensor:
    """F-score per shape [B], in [0, 1], from the *squared* nearest-neighbour distances of :func:`chamfer_distance`.

    Args:
        dist_xy: [B, N], squared distance from each generated point to the ground truth (``ChamferResult.dist_xy``).
        dist_yx: [B, M], squared distance from each ground-truth point to the generated points.
        threshold: the squared distance below which a point counts as matched.

    Convention of the official AtlasNet code: the threshold is on the squared distance (default 0.001, i.e. a
    Euclidean radius of ~0.0316 in unit-ball units). Precision is measured on the x side (generated), recall on the
    y side (ground truth). Shapes where both are 0 score 0.
    """
    if threshold <= 0:
        raise ValueError(f"fscore: threshold must be positive, got {threshold}")
    precision = (dist_xy < threshold).float().mean(1)
    recall = (dist_yx < threshold).float().mean(1)
    denom = precision + recall
    return torch.where(denom > 0, 2 * precision * recall / denom.clamp_min(1e-12), torch.zeros_like(denom))
