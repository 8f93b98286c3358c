"""Colourings that belong to a picture rather than to the data: the checkerboard of a UV map."""

from __future__ import annotations

import numpy as np

__all__ = ["checker_colors"]


def checker_colors(uv, squares: int = 8, colors=((235, 235, 235), (60, 60, 60))) -> np.ndarray:
    """RGB uint8 [n, 3]: the checkerboard of ``squares`` x ``squares`` squares over the unit square, looked up at
    each UV [n, 2] (``colors[0]`` where floor(u s) + floor(v s) is even). On a surface, squares that stay squares
    of one size mean a map without distortion (as ``parameterization.checker_texture`` shows on a textured mesh)."""
    uv = np.asarray(uv, np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"checker_colors: uv must be [n, 2], got shape {list(uv.shape)}")
    odd = np.floor(uv * squares).astype(np.int64).sum(1) % 2 == 1
    return np.where(odd[:, None], np.asarray(colors[1], np.uint8), np.asarray(colors[0], np.uint8))
