"""Meshes from a learned atlas (paper section 4.3): propagate the template's regular triangulation to 3D.

``generate`` is any function from template samples [1, K, P, d] to points [1, K, P, 3] -- a directly fitted atlas
(``atlasnet_lib.paper.fitting``), or a trained network's decoder at one latent code (``AtlasNet.generate_mesh``
wraps that case, with the template's coordinates per vertex). Points are generated in chunks of the template so a
very fine mesh (122,500 vertices and more) needs memory for one chunk of activations only.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from .files import atomic_write, check_output_format
from .templates import template_grid

__all__ = [
    "grid_mesh",
    "decode_grid",
    "patch_colors",
    "save_mesh",
]


@torch.no_grad()
def grid_mesh(
    generate: Callable[[torch.Tensor], torch.Tensor],
    template: str,
    n_patches: int,
    n_points: int,
    chunk: int = 20_000,
    mesh: tuple[np.ndarray, np.ndarray] | None = None,
    device: str | torch.device = "cpu",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mesh of an atlas: ``generate`` at the template's regular grid, with the grid's triangulation.

    Args:
        generate: template samples [1, K, P', d] -> points [1, K, P', 3] (any leading shape with K * P' * 3 values).
        template: "square", "sphere" or "mesh".
        n_patches: K (1 for the sphere and the mesh).
        n_points: the mesh has at least this many vertices.
        chunk: template samples per call of ``generate``, about.
        mesh: the template (V, F) when ``template`` is "mesh".
        device: where ``generate`` runs.

    Returns:
        (V, F, patch_ids): V [n, 3] float32, F [m, 3] int64, the patch id of each vertex [n] int64; CPU arrays, in
        ``generate``'s frame.
    """
    grid, F = template_grid(template, n_patches, n_points, mesh)  # [K, P, d]
    K, P, _ = grid.shape
    return decode_grid(generate, grid, chunk, device), F, np.repeat(np.arange(K), P)


@torch.no_grad()
def decode_grid(
    generate: Callable[[torch.Tensor], torch.Tensor],
    grid: np.ndarray,
    chunk: int = 20_000,
    device: str | torch.device = "cpu",
) -> np.ndarray:
    """``generate`` on template samples ``grid`` [K, P, d], about ``chunk`` samples at a time, on ``device``:
    the points [K * P, 3] float32, patch by patch, as a CPU array. ``generate`` receives [1, K, P', d] float32
    tensors (P' <= ``chunk // K``) and returns K * P' points."""
    K, P, _ = grid.shape
    grid_t = torch.from_numpy(np.ascontiguousarray(grid, np.float32)).to(device)
    per_patch = max(1, chunk // K)
    parts = [generate(grid_t[None, :, s : s + per_patch]).reshape(K, -1, 3) for s in range(0, P, per_patch)]
    return torch.cat(parts, dim=1).reshape(-1, 3).float().cpu().numpy()


def patch_colors(patch_ids: np.ndarray, cmap: str = "tab20") -> np.ndarray:
    """RGBA uint8 colour per vertex [n, 4] from its patch id [n], by matplotlib colormap ``cmap``: with "tab20" one
    distinct colour per patch, cycling after 20; another colormap is given the ids as they are."""
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    import matplotlib

    colors = matplotlib.colormaps[cmap](np.asarray(patch_ids) % 20 / 19.0 if cmap == "tab20" else patch_ids)
    return (np.asarray(colors) * 255).round().astype(np.uint8)


def save_mesh(
    path: str | os.PathLike,
    V: np.ndarray,
    F: np.ndarray | None,
    vertex_colors: np.ndarray | None = None,
    overwrite: bool = True,
) -> Path:
    """Write a mesh or a point cloud to ``path``, atomically; returns the path written.

    Args:
        path: the file; its suffix gives the format: a mesh .ply, .obj, .glb, .off, .stl; a point cloud .ply, .obj,
            or a point format (.xyz: text columns, .npy: float32 [N, 3]), which writes the vertices only. Another
            suffix raises ``InputError`` naming the accepted ones.
        V: vertices [n, 3].
        F: faces [m, 3], or None for a point cloud.
        vertex_colors: RGBA uint8 [n, 4] (e.g. :func:`patch_colors`), or None; not written to .xyz or .npy.
        overwrite: False: raise ``FileExistsError`` rather than replace an existing file.

    Atomically: a temp file in the same folder, then a rename, so an interrupted export never leaves a half-written
    file. A folder that cannot take it (full disk, read-only, no permission) raises ``checks.OutputError`` naming
    the path and the cause, leaving nothing behind."""
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    path = Path(path)
    suffix = path.suffix.lower()
    check_output_format(path, mesh=F is not None)
    points_only = F is None or suffix in (".xyz", ".npy")
    if suffix == ".npy":
        return atomic_write(path, lambda tmp: np.save(tmp, np.asarray(V, np.float32)), overwrite)
    if points_only:
        mesh = trimesh.PointCloud(np.asarray(V), colors=None if suffix == ".xyz" else vertex_colors)
    else:
        mesh = trimesh.Trimesh(np.asarray(V), np.asarray(F), vertex_colors=vertex_colors, process=False)
    return atomic_write(path, lambda tmp: mesh.export(tmp, file_type=suffix.lstrip(".")), overwrite)
