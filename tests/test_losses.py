"""Chamfer and F-score against the brute-force reference (the official algorithm in float64)."""

import pytest
import torch

from atlasnet_lib.losses import chamfer_bruteforce, chamfer_distance, fscore

METHODS = ["kdtree", "chunked"]


def _rel(a, b):
    return ((a - b).abs().max() / b.abs().max().clamp_min(1e-30)).item()


def _value_and_grads(fn, x, y):
    x = x.clone().requires_grad_(True)
    y = y.clone().requires_grad_(True)
    res = fn(x, y)
    # Weighted per-shape sum so a wrong per-shape value or a batch mix-up changes the gradient too.
    weights = torch.arange(1, res.loss.shape[0] + 1, dtype=res.loss.dtype)
    (res.loss * weights).sum().backward()
    return res, x.grad, y.grad


def _check_against_bruteforce(x, y, method, chunk=1024):
    ours, gx, gy = _value_and_grads(lambda a, b: chamfer_distance(a, b, method=method, chunk=chunk), x, y)
    ref, rx, ry = _value_and_grads(chamfer_bruteforce, x, y)
    assert _rel(ours.loss, ref.loss) <= 1e-5
    assert _rel(ours.dist_xy, ref.dist_xy.to(ours.dist_xy.dtype)) <= 1e-5
    assert _rel(ours.dist_yx, ref.dist_yx.to(ours.dist_yx.dtype)) <= 1e-5
    assert _rel(gx, rx) <= 1e-5 and _rel(gy, ry) <= 1e-5
    return ours, ref


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("shape", [(4, 500, 300, 3), (3, 1, 257, 3), (2, 300, 1, 3), (1, 1, 1, 3), (5, 200, 700, 6)])
def test_chamfer_matches_bruteforce_on_random_inputs(method, dtype, shape):
    b, n, m, d = shape
    g = torch.Generator().manual_seed(n * 7 + m)
    x = torch.randn(b, n, d, generator=g).to(dtype)
    y = (torch.randn(b, m, d, generator=g) * 0.5 + 0.1).to(dtype)
    _check_against_bruteforce(x, y, method, chunk=64)


@pytest.mark.parametrize("method", METHODS)
def test_chamfer_matches_bruteforce_when_clouds_are_far_apart_and_scaled(method):
    g = torch.Generator().manual_seed(1)
    x = torch.rand(3, 400, 3, generator=g, dtype=torch.float64) * 1e3
    y = torch.rand(3, 350, 3, generator=g, dtype=torch.float64) * 1e-3 + 5e3
    _check_against_bruteforce(x, y, method)


@pytest.mark.parametrize("method", METHODS)
def test_chamfer_never_matches_across_shapes_of_a_batch(method):
    # Shape 1's x sits on top of shape 0's y: a batch mix-up would find zero distances.
    y = torch.stack([torch.zeros(50, 3, dtype=torch.float64), torch.full((50, 3), 10.0, dtype=torch.float64)])
    x = torch.stack([torch.full((40, 3), 1.0, dtype=torch.float64), torch.zeros(40, 3, dtype=torch.float64)])
    res = chamfer_distance(x, y, method=method)
    assert torch.allclose(res.loss, torch.tensor([6.0, 600.0], dtype=torch.float64))


@pytest.mark.parametrize("method", METHODS)
def test_chamfer_handles_duplicate_points(method):
    g = torch.Generator().manual_seed(3)
    base = torch.randn(2, 100, 3, generator=g, dtype=torch.float64)
    y = torch.cat([base, base, base[:, :10]], dim=1)  # every point of y repeated
    x = torch.cat([base[:, :30], torch.randn(2, 70, 3, generator=g, dtype=torch.float64)], dim=1)
    ours, gx, gy = _value_and_grads(lambda a, b: chamfer_distance(a, b, method=method), x, y)
    ref, rx, ry = _value_and_grads(chamfer_bruteforce, x, y)
    assert _rel(ours.loss, ref.loss) <= 1e-5
    assert _rel(gx, rx) <= 1e-5

    # Among identical copies in y either may be chosen: compare y-gradients summed over the copies of a point.
    def fold(g):
        return g[:, :100] + g[:, 100:200] + torch.nn.functional.pad(g[:, 200:], (0, 0, 0, 90))

    assert _rel(fold(gy), fold(ry)) <= 1e-5
    # And the returned index must point at a true nearest neighbour.
    d_at_idx = ((x - torch.gather(y, 1, ours.idx_xy[..., None].expand(-1, -1, 3))) ** 2).sum(-1)
    assert torch.allclose(d_at_idx, ref.dist_xy, atol=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_chamfer_value_is_exact_on_ties(method):
    # Every x lies exactly halfway between two y points on an integer grid: two minimisers at the same distance.
    y = torch.tensor([[[0.0, 0, 0], [2.0, 0, 0], [0.0, 2, 0], [2.0, 2, 0]]], dtype=torch.float64)
    x = torch.tensor([[[1.0, 0, 0], [0.0, 1, 0], [1.0, 2, 0], [2.0, 1, 0], [1.0, 1, 0]]], dtype=torch.float64)
    ours = chamfer_distance(x, y, method=method)
    ref = chamfer_bruteforce(x, y)
    assert torch.equal(ours.dist_xy, ref.dist_xy)
    assert torch.equal(ours.dist_yx, ref.dist_yx)
    assert torch.allclose(ours.loss, torch.tensor([(1 + 1 + 1 + 1 + 2) / 5 + 1.0], dtype=torch.float64))


def test_chamfer_is_symmetric_and_zero_on_identical_sets():
    g = torch.Generator().manual_seed(5)
    x = torch.randn(2, 300, 3, generator=g, dtype=torch.float64)
    y = torch.randn(2, 200, 3, generator=g, dtype=torch.float64)
    assert torch.allclose(chamfer_distance(x, y).loss, chamfer_distance(y, x).loss)
    assert torch.equal(chamfer_distance(x, x).loss, torch.zeros(2, dtype=torch.float64))


@pytest.mark.parametrize(
    "bad, match",
    [
        ((torch.zeros(2, 10), torch.zeros(2, 10)), r"\[B, N, D\]"),
        ((torch.zeros(2, 10, 3), torch.zeros(3, 10, 3)), "batch size and point dimension"),
        ((torch.zeros(2, 10, 3), torch.zeros(2, 10, 6)), "batch size and point dimension"),
        ((torch.zeros(2, 0, 3), torch.zeros(2, 10, 3)), "empty point set"),
        ((torch.zeros(2, 4, 3, dtype=torch.long), torch.zeros(2, 4, 3, dtype=torch.long)), "floating point"),
        ((torch.full((1, 4, 3), float("nan")), torch.zeros(1, 4, 3)), "NaN or Inf"),
    ],
)
def test_chamfer_rejects_bad_inputs_with_a_clear_error(bad, match):
    with pytest.raises((ValueError, TypeError), match=match):
        chamfer_distance(*bad)


def test_fscore_uses_squared_distance_threshold():
    # Distances 0.03 (squared 0.0009 < 0.001) match; 0.04 (squared 0.0016) do not.
    dist_xy = torch.tensor([[0.03**2, 0.04**2, 0.0, 0.0]])
    dist_yx = torch.tensor([[0.03**2, 0.04**2]])
    p, r = 0.75, 0.5
    assert torch.allclose(fscore(dist_xy, dist_yx), torch.tensor([2 * p * r / (p + r)]))
    assert fscore(torch.ones(1, 3), torch.ones(1, 3)).item() == 0.0
    with pytest.raises(ValueError, match="threshold"):
        fscore(dist_xy, dist_yx, threshold=0.0)


def test_kdtree_query_threads_follow_torch_and_never_change_the_answer():
    from atlasnet_lib.losses import _THREADED_QUERY, _query_workers

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        assert _query_workers(None, 10 * _THREADED_QUERY) == 1
        torch.set_num_threads(2)
        assert _query_workers(None, 10 * _THREADED_QUERY) == 2
        assert _query_workers(None, _THREADED_QUERY - 1) == 1  # a small query: one thread is faster
        assert _query_workers(-1, 10) == -1  # an explicit choice is kept
        g = torch.Generator().manual_seed(0)
        x, y = torch.rand(4, 3000, 3, generator=g), torch.rand(4, 2000, 3, generator=g)
        results = [chamfer_distance(x, y, workers=w) for w in (None, 1, -1)]
        for r in results[1:]:
            assert torch.equal(r.idx_xy, results[0].idx_xy) and torch.equal(r.idx_yx, results[0].idx_yx)
            assert torch.equal(r.loss, results[0].loss)
    finally:
        torch.set_num_threads(before)
