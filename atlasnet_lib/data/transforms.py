"""Normalisation and training-time augmentation, as the official AtlasNet ``pointcloud_processor`` does them.

- UnitBall (default): subtract the centroid (mean point), divide by the largest distance to it.
- BoundingBox: subtract the bounding-box centre, divide by the largest half-extent (isotropic).
- Identity: leave the shape alone.

A training shape's parameters come from its full cached cloud (30k points; a mesh source: the fixed 30k-point
sample of ``sampling.normalization_cloud``), not the per-item subsample, so one shape is normalised the same way every
time and its ground-truth mesh can be normalised identically. A user's input or a template is normalised by its own
points (:func:`normalize`).

Shape mixing (not official, ``shape_mixing`` and the single-view ``mixed_renders``): two shapes of one category cut
by an axis-aligned plane and joined (:func:`mixing_cut`, :func:`join_at_cut`).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

NORMALIZATIONS = ("UnitBall", "BoundingBox", "Identity")


def normalization_params(points: np.ndarray, mode: str = "UnitBall"):
    """The normalisation of a shape: (center float64 [3], scale float) such that the normalised shape is
    (x - center) / scale.

    Args:
        points: [n, 3], the shape's points (for a training shape: its full fixed cloud).
        mode: ``"UnitBall"``, ``"BoundingBox"`` or ``"Identity"`` (see the module docstring).
    """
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


def normalize(points: np.ndarray, mode: str = "UnitBall"):
    """(normalised points float64 [n, 3], center [3], scale): ``points`` normalised by their own parameters -- a
    user's input, a template. A training shape is normalised by the parameters of its fixed cloud instead
    (``ShapeDataset.normalization_of``), whichever points of it an item draws."""
    points = np.asarray(points, np.float64)
    center, scale = normalization_params(points, mode)
    return (points - center) / scale, center, scale


def augment(points, normals, rng, anisotropic_scaling=False, axis_rotation=False, random_flips=False, random_warp=0.0):
    """Official AtlasNet augmentations, applied in the order of the arguments; normals follow (inverse-transpose,
    renormalised).

    Args:
        points: [n, 3].
        normals: unit normals [n, 3], or None.
        rng: the ``np.random.Generator`` that draws every random choice.
        anisotropic_scaling: per-axis factors uniform in [0.75, 1.25].
        axis_rotation: a uniform angle about the up axis (+Y here).
        random_flips: each of X and Z mirrored with probability 1/2 (Y, the up axis, never).
        random_warp: not official; 0 = off. Then a smooth random deformation of that RMS amplitude
            (:func:`smooth_warp`), so a few training shapes stand for a neighbourhood of plausible shapes rather
            than for themselves.

    Returns:
        (points float32 [n, 3], normals float32 [n, 3] or None); the inputs unchanged when every augmentation is
        off.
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
    linear = not np.array_equal(M, np.eye(3))
    if not linear and not random_warp:
        return points, normals
    if linear:
        points = points @ M.T
        if normals is not None:
            normals = normals @ np.linalg.inv(M)  # (M^-T n) as row vectors
            normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    if random_warp:
        points, normals = smooth_warp(points, normals, rng, random_warp)
    return points.astype(np.float32), None if normals is None else normals.astype(np.float32)


MIX_QUANTILES = (0.25, 0.75)  # shape mixing's cut: at a uniform fraction in this range of both shapes' extent


def mixing_cut(a: np.ndarray, b: np.ndarray, rng) -> tuple[int, float]:
    """(axis, position) of the cut that mixes the shapes of points ``a`` and ``b`` ([n, 3], each in its normalised
    frame): a random axis, then a position at a uniform fraction in ``MIX_QUANTILES`` of both shapes' extent along
    it, drawn from ``rng`` in that order."""
    axis = int(rng.integers(3))
    lo = min(a[:, axis].min(), b[:, axis].min())
    hi = max(a[:, axis].max(), b[:, axis].max())
    return axis, lo + rng.uniform(*MIX_QUANTILES) * (hi - lo)


def join_at_cut(a, b, axis: int, cut: float, both_sides: bool = True):
    """The mixed shape: the points of ``a`` below the cut and those of ``b`` at or above it.

    Args:
        a, b: (points [n, 3], normals [n, 3] or None) of each shape, each in its normalised frame.
        axis: the cut's axis, 0..2.
        cut: the cut's position along it.
        both_sides: return None when either side is empty (a training item then stays itself); False keeps
            whichever side there is (a mixed variant, already rendered).

    Returns:
        (points, normals or None; normals only when both shapes have them), or None when no point is left.
    """
    keep_a, keep_b = a[0][:, axis] < cut, b[0][:, axis] >= cut
    if (both_sides and not (keep_a.any() and keep_b.any())) or not (keep_a.any() or keep_b.any()):
        return None
    points = np.concatenate([a[0][keep_a], b[0][keep_b]])
    normals = None if a[1] is None or b[1] is None else np.concatenate([a[1][keep_a], b[1][keep_b]])
    return points, normals


WARP_WAVES = 4  # sine waves summed by smooth_warp
WARP_FREQUENCIES = (0.25, 0.75)  # their frequency range, in cycles per unit length (the unit ball is 2 across)


def smooth_warp(points, normals, rng, amplitude):
    """A smooth random deformation, x + sum_k a_k sin(2 pi f_k . x + phi_k): ``WARP_WAVES`` sine waves of random
    directions, frequencies in ``WARP_FREQUENCIES`` and phases, displacement vectors a_k ~ N(0, (amplitude^2 /
    WARP_WAVES) I), so the RMS displacement is about ``amplitude``.

    Low frequencies bend, taper and bulge whole parts (a chair's back leans, a wing sweeps) without wrinkling the
    surface; while every wave's slope (2 pi |f| |a|) stays below 1 the map is one-to-one.

    Args:
        points: [n, 3] in the normalised frame.
        normals: unit normals [n, 3], or None; they follow the Jacobian (n' ~ J^-T n), renormalised.
        rng: the ``np.random.Generator`` that draws the waves (the same generator state gives the same map).
        amplitude: RMS displacement, >= 0.

    Returns:
        (warped points float64 [n, 3], normals float64 [n, 3] or None).
    """
    if amplitude < 0:
        raise ValueError(f"random_warp amplitude must be >= 0, got {amplitude}")
    directions = rng.normal(size=(WARP_WAVES, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    freq = 2 * np.pi * rng.uniform(*WARP_FREQUENCIES, WARP_WAVES)[:, None] * directions  # [W, 3]
    phase = rng.uniform(0, 2 * np.pi, WARP_WAVES)
    disp = rng.normal(0, amplitude / np.sqrt(WARP_WAVES), (WARP_WAVES, 3))  # [W, 3]
    arg = np.asarray(points, np.float64) @ freq.T + phase  # [n, W]
    warped = points + np.sin(arg) @ disp
    if normals is not None:
        # J = I + sum_k cos(arg_k) disp_k freq_k^T; J^-T n per point
        J = np.eye(3) + np.einsum("nw,wi,wj->nij", np.cos(arg), disp, freq)
        normals = np.linalg.solve(np.transpose(J, (0, 2, 1)), np.asarray(normals, np.float64)[..., None])[..., 0]
        normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    return warped, normals


IMAGE_SHIFT = 0.08  # augment_images: largest shift, as a fraction of the image's half-width
IMAGE_SCALE = (0.9, 1.1)  # and the zoom range


def augment_images(images, generator):
    """Single-view training augmentation of renders on white (not official): a random zoom in ``IMAGE_SCALE`` and
    shift up to ``IMAGE_SHIFT`` (the border -- white -- fills in), a random permutation of the colour channels, and
    a random darkening or lightening of the object against the white background, per image.

    With ~100 training shapes a shape's colours identify it, so an image encoder can memorise renders by colour
    instead of reading their silhouette and shading; permuted colours take that shortcut away.

    Args:
        images: [B, 3, H, W] in [0, 1], on any device.
        generator: the CPU ``torch.Generator`` that draws every random choice.

    Returns:
        [B, 3, H, W] in [0, 1], on the device of ``images``.
    """
    B = images.shape[0]
    u = torch.rand(B, 4, generator=generator)
    scale = IMAGE_SCALE[0] + (IMAGE_SCALE[1] - IMAGE_SCALE[0]) * u[:, 0]
    theta = torch.zeros(B, 2, 3)
    theta[:, 0, 0] = theta[:, 1, 1] = 1 / scale
    theta[:, :, 2] = (u[:, 1:3] * 2 - 1) * IMAGE_SHIFT
    grid = F.affine_grid(theta.to(images), list(images.shape), align_corners=False)
    out = F.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=False)
    perm = torch.argsort(torch.rand(B, 3, generator=generator), dim=1)
    out = torch.gather(out, 1, perm[:, :, None, None].expand_as(out).to(out.device))
    ink = (0.7 + 0.6 * u[:, 3]).to(out)[:, None, None, None]  # scales the distance to white
    return (1 - (1 - out) * ink).clamp(0, 1)
