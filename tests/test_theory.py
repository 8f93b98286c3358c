"""Proposition 1, numerically: a ReLU patch MLP is piecewise affine with exact Jacobians."""

import pytest
import torch

from atlasnet_lib.models import PatchDecoder
from atlasnet_lib.paper.theory import activation_patterns, linear_regions, patch_jacobians


def _decoder(seed=0):
    torch.manual_seed(seed)
    return PatchDecoder(3, 2, 0, (24, 16), batch_norm=False, output_activation="none").double()


def test_patch_jacobians_equal_autograd():
    dec = _decoder()
    uv = torch.rand(20, 2, dtype=torch.float64)
    A = patch_jacobians(dec, 1, uv)
    for i in range(len(uv)):

        def f(p):
            s = torch.zeros(1, 3, 1, 2, dtype=torch.float64)
            s = s.index_put((torch.tensor([0]), torch.tensor([1]), torch.tensor([0])), p[None])
            return dec(s, torch.zeros(1, 0, dtype=torch.float64))[0, 1, 0]

        J = torch.autograd.functional.jacobian(f, uv[i])
        assert torch.allclose(J, A[i], atol=1e-10)


def test_map_is_affine_inside_each_linear_region():
    dec = _decoder(1)
    labels, n = linear_regions(dec, 0, resolution=120)
    assert n > 5
    uv = torch.rand(4000, 2, dtype=torch.float64)
    masks, out = activation_patterns(dec, 0, uv)
    key = torch.cat(masks, 1)
    A = patch_jacobians(dec, 0, uv)
    # Two points with the same activation pattern are mapped by the same affine map: f(q) - f(p) = A (q - p).
    same = (key[:, None, :] == key[None, :200, :]).all(-1).nonzero()
    same = same[same[:, 0] != same[:, 1]][:500]
    assert len(same) > 50
    p, q = same[:, 1], same[:, 0]
    assert torch.allclose(out[q] - out[p], (A[p] @ (uv[q] - uv[p]).unsqueeze(-1)).squeeze(-1), atol=1e-10)


def test_linear_regions_refuse_batch_norm_decoders():
    dec = PatchDecoder(1, 2, 0, (8,), batch_norm=True, output_activation="none")
    with pytest.raises(ValueError, match="batch-norm"):
        linear_regions(dec, 0, 10)
