"""Paper section 3 made measurable: a ReLU MLP from the unit square is piecewise affine (Proposition 1).

For one patch of a :class:`~atlasnet_lib.models.PatchDecoder` without batch-norm, every point of the square has
an *activation pattern* (which hidden units are on). Points sharing a pattern form a convex polygon on which the
MLP is one affine map ``f(x) = A x + b`` with ``A = W_L D_{L-1} W_{L-1} ... D_0 W_0`` (``D_i`` the 0/1 masks): the
image of that polygon is a flat piece of surface, a 2-manifold wherever ``rank A = 2``.
"""

from __future__ import annotations

import numpy as np
import torch

from ..models import PatchDecoder

__all__ = ["activation_patterns", "linear_regions", "patch_jacobians"]


def _check(decoder: PatchDecoder, patch: int) -> None:
    if decoder.batch_norm:
        raise ValueError(
            "linear regions are defined for decoders without batch-norm (eval-mode BN is affine: fold it in first)"
        )
    if not 0 <= patch < decoder.n_patches:
        raise ValueError(f"patch {patch} out of range [0, {decoder.n_patches})")


@torch.no_grad()
def activation_patterns(
    decoder: PatchDecoder, patch: int, uv: torch.Tensor, latent: torch.Tensor | None = None
) -> tuple[list[torch.Tensor], torch.Tensor]:
    """Masks of every hidden layer (list of bool [n, width]) and the output points [n, 3] for template points
    ``uv`` [n, d] of one patch."""
    _check(decoder, patch)
    h = uv.to(decoder.weights[0].dtype)
    masks = []
    n_layers = len(decoder.weights)
    for i in range(n_layers):
        h = h @ decoder.weights[i][patch].T + decoder.biases[i][patch]
        if i == 0 and latent is not None and decoder.latent_dim > 0:
            z = latent if decoder.latent_injection == "add" else latent @ decoder.latent_weight[patch].T
            h = h + z
        if i < n_layers - 1:
            masks.append(h > 0)
            h = torch.relu(h)
    return masks, torch.tanh(h) if decoder.output_tanh else h


def linear_regions(
    decoder: PatchDecoder, patch: int = 0, resolution: int = 400, latent: torch.Tensor | None = None
) -> tuple[np.ndarray, int]:
    """Label image [resolution, resolution] of the linear regions of one patch on [0, 1]^2 (rows = v, cols = u),
    labels 0..n-1 in order of first appearance, and the number n of regions seen at that resolution."""
    v, u = torch.meshgrid(torch.linspace(0, 1, resolution), torch.linspace(0, 1, resolution), indexing="ij")
    uv = torch.stack([u.ravel(), v.ravel()], 1)
    masks, _ = activation_patterns(decoder, patch, uv, latent)
    bits = torch.cat(masks, 1).numpy()
    _, first, labels = np.unique(np.packbits(bits, axis=1), axis=0, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))  # relabel by first appearance: stable colours
    return order[labels.reshape(-1)].reshape(resolution, resolution), len(first)


@torch.no_grad()
def patch_jacobians(
    decoder: PatchDecoder, patch: int, uv: torch.Tensor, latent: torch.Tensor | None = None
) -> torch.Tensor:
    """The exact 3 x 2 Jacobian A of the affine piece containing each template point: [n, 3, d]."""
    masks, _ = activation_patterns(decoder, patch, uv, latent)
    if decoder.output_tanh:
        raise ValueError("with a tanh output the map is not piecewise affine; use a decoder with output 'none'")
    W = [w[patch] for w in decoder.weights]
    A = W[0].expand(len(uv), -1, -1)  # [n, w0, d]
    for i, m in enumerate(masks):
        A = W[i + 1] @ (m.to(A.dtype).unsqueeze(-1) * A)
    return A
