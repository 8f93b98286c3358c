"""Templates AtlasNet deforms: K unit-square patches, the unit sphere, or a template mesh (paper sections 3, 4.3).

Training draws fresh random samples at every step (paper, "Sampling ... is repeated at each training step"); this
module draws them *per shape*, where the official code reuses one draw for the whole batch. Evaluation and meshing
use regular grids, whose triangulations carry over to 3D ("propagate the patch-grid edges").

Arrays follow libigl's habits: ``V`` vertices (n x d float), ``F`` faces (m x 3 int64).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from . import checks

__all__ = [
    "square_samples",
    "square_grid",
    "patch_grid",
    "grid_shape_for",
    "sphere_samples",
    "sphere_mesh",
    "mesh_samples",
    "mesh_grid",
    "template_samples",
    "template_grid",
    "grid_bytes",
]


def square_samples(
    batch: int,
    n_patches: int,
    n_per_patch: int,
    generator: torch.Generator | None = None,
    device: torch.device | str = "cpu",
) -> torch.Tensor:
    """Uniform random points in [0, 1]^2, drawn independently for every shape and patch.

    Args:
        batch: B, the number of shapes.
        n_patches: K.
        n_per_patch: P, samples per patch.
        generator: the random stream (drawn on the CPU, so a seed gives the same samples on any device).
        device: where the samples go.

    Returns:
        FloatTensor of shape (B, K, P, 2), uv coordinates.
    """
    if min(batch, n_patches, n_per_patch) < 1:
        raise ValueError(
            f"square_samples: batch, n_patches and n_per_patch must be >= 1, got {batch}, {n_patches}, {n_per_patch}"
        )
    return torch.rand(batch, n_patches, n_per_patch, 2, generator=generator).to(device)


def grid_shape_for(n_points: int) -> tuple[int, int]:
    """Rows x cols of the most square regular grid with at least ``n_points`` vertices (e.g. 100 -> 10 x 10)."""
    if n_points < 4:
        raise ValueError(f"a grid needs at least 4 vertices (2 x 2), asked for {n_points}")
    rows = max(2, math.isqrt(n_points))
    cols = max(2, math.ceil(n_points / rows))
    return rows, cols


def square_grid(rows: int, cols: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Regular grid on [0, 1]^2 with its triangulation: V [rows*cols, 2] float32, F [2(rows-1)(cols-1), 3].

    Vertex (i, j) is row-major index i*cols + j, u = j/(cols-1), v = i/(rows-1). Triangles are counter-clockwise in
    the uv plane, so propagated patches keep a consistent orientation.
    """
    cols = rows if cols is None else cols
    if rows < 2 or cols < 2:
        raise ValueError(f"square_grid needs at least 2 x 2 vertices, got {rows} x {cols}")
    v, u = np.meshgrid(np.linspace(0.0, 1.0, rows), np.linspace(0.0, 1.0, cols), indexing="ij")
    V = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float32)
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    a = (i * cols + j).ravel()
    b, c, d = a + 1, a + cols, a + cols + 1
    F = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.int64)
    return V, F


def patch_grid(n_patches: int, rows: int, cols: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The same grid for each of K patches: V [K, n, 2] and F [K*m, 3] indexing the flattened K*n vertices."""
    V, F = square_grid(rows, cols)
    offsets = (np.arange(n_patches) * len(V))[:, None, None]
    return np.broadcast_to(V, (n_patches, *V.shape)).copy(), (F[None] + offsets).reshape(-1, 3)


def sphere_samples(
    batch: int, n_points: int, generator: torch.Generator | None = None, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """Uniform random points on the unit sphere, drawn anew for every shape.

    Args:
        batch: B, the number of shapes.
        n_points: P, samples per shape.
        generator: the random stream (drawn on the CPU, so a seed gives the same samples on any device).
        device: where the samples go.

    Returns:
        FloatTensor of shape (B, 1, P, 3): unit vectors, one 'patch'.
    """
    if min(batch, n_points) < 1:
        raise ValueError(f"sphere_samples: batch and n_points must be >= 1, got {batch}, {n_points}")
    g = torch.randn(batch, 1, n_points, 3, generator=generator)
    # A Gaussian sample of norm ~0 has probability ~0 but would divide by zero; clamp keeps it finite.
    return (g / g.norm(dim=-1, keepdim=True).clamp_min(1e-12)).to(device)


def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    t = (1.0 + math.sqrt(5.0)) / 2.0
    V = np.array(
        [
            [-1, t, 0],
            [1, t, 0],
            [-1, -t, 0],
            [1, -t, 0],
            [0, -1, t],
            [0, 1, t],
            [0, -1, -t],
            [0, 1, -t],
            [t, 0, -1],
            [t, 0, 1],
            [-t, 0, -1],
            [-t, 0, 1],
        ],
        dtype=np.float64,
    )
    F = np.array(
        [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ],
        dtype=np.int64,
    )
    return V / np.linalg.norm(V, axis=1, keepdims=True), F


def sphere_mesh(n_vertices: int | None = None, frequency: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Regular triangulated unit sphere (geodesic icosphere) at any resolution: V [10f^2+2, 3], F [20f^2, 3].

    Each icosahedron edge is cut into ``frequency`` f segments (any f >= 1, so the vertex count is not limited to
    the powers of 4 of repeated subdivision, e.g. 2562 = f 16). Pass ``n_vertices`` to get the smallest f with at
    least that many vertices. Faces are outward-oriented (counter-clockwise seen from outside).
    """
    if (n_vertices is None) == (frequency is None):
        raise ValueError("sphere_mesh: pass exactly one of n_vertices or frequency")
    if frequency is None:
        if n_vertices < 12:
            raise ValueError(f"sphere_mesh: at least 12 vertices (an icosahedron), asked for {n_vertices}")
        frequency = max(1, math.ceil(math.sqrt((n_vertices - 2) / 10.0)))
    if frequency < 1:
        raise ValueError(f"sphere_mesh: frequency must be >= 1, got {frequency}")
    f = frequency
    V0, F0 = _icosahedron()
    # Barycentric lattice (i, j) with i + j <= f on each face; shared edge/corner vertices are merged below.
    ii, jj = np.meshgrid(np.arange(f + 1), np.arange(f + 1), indexing="ij")
    keep = ii + jj <= f
    ii, jj = ii[keep], jj[keep]
    local = {(a, b): k for k, (a, b) in enumerate(zip(ii.tolist(), jj.tolist()))}
    tris = []
    for a in range(f):
        for b in range(f - a):
            tris.append((local[a, b], local[a + 1, b], local[a, b + 1]))
            if a + b < f - 1:
                tris.append((local[a + 1, b], local[a + 1, b + 1], local[a, b + 1]))
    tris = np.array(tris, dtype=np.int64)
    w1, w2 = ii / f, jj / f
    w0 = 1.0 - w1 - w2
    pts = (
        w0[None, :, None] * V0[F0[:, 0]][:, None]
        + w1[None, :, None] * V0[F0[:, 1]][:, None]
        + w2[None, :, None] * V0[F0[:, 2]][:, None]
    ).reshape(-1, 3)
    faces = (tris[None] + (np.arange(len(F0)) * len(ii))[:, None, None]).reshape(-1, 3)
    # Merge coincident lattice points of neighbouring faces (exact up to rounding) before projecting.
    key = np.round(pts * (8 * f), 0).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    V = pts[first]
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    F = inverse.reshape(-1)[faces]
    # Orient outward: the normal of every face should point away from the centre.
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    flip = (n * V[F].mean(1)).sum(1) < 0
    F[flip] = F[flip][:, [0, 2, 1]]
    return V.astype(np.float32), F


def mesh_samples(
    V: torch.Tensor, F: torch.Tensor, batch: int, n_points: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Uniform random points on a template mesh's surface (area-weighted), drawn anew for every shape.

    Args:
        V: FloatTensor of shape (n, 3), the template's vertices.
        F: LongTensor of shape (m, 3), its faces.
        batch: B, the number of shapes.
        n_points: P, samples per shape.
        generator: the random stream (a CPU generator: the draws are made on the CPU).

    Returns:
        Tensor of shape (B, 1, P, 3), V's dtype, on V's device: points of the template's surface, one 'patch'.

    The paper's "1 Ref. Human" row deforms a reference human this way instead of a square or a sphere.
    """
    tri = V[F]  # [m, 3, 3]
    area = torch.linalg.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).norm(dim=-1)
    face = torch.multinomial(area.cpu(), batch * n_points, replacement=True, generator=generator)
    uv = torch.rand(batch * n_points, 2, generator=generator)
    flip = uv.sum(1) > 1
    uv[flip] = 1 - uv[flip]
    t = tri.cpu()[face]
    pts = t[:, 0] + uv[:, :1] * (t[:, 1] - t[:, 0]) + uv[:, 1:] * (t[:, 2] - t[:, 0])
    return pts.view(batch, 1, n_points, 3).to(V.device)


def mesh_grid(V: np.ndarray, F: np.ndarray, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """The template mesh itself, midpoint-subdivided until it has at least ``n_points`` vertices: V [1, n, 3] float32
    (one patch) and F [m, 3] int64."""
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
    while len(V) < n_points:
        V, F = trimesh.remesh.subdivide(V, F)
    return V.astype(np.float32)[None], F


def template_samples(
    template: str,
    batch: int,
    n_patches: int,
    n_points: int,
    generator: torch.Generator | None = None,
    device: torch.device | str = "cpu",
    mesh: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> torch.Tensor:
    """Random training samples of a template for ``n_points`` output points in all, drawn anew for every shape.

    Args:
        template: "square", "sphere" or "mesh".
        batch: B, the number of shapes.
        n_patches: K (1 for the sphere and the mesh).
        n_points: points per shape in all, split evenly over the patches.
        generator: the random stream.
        device: where the samples go.
        mesh: (V, F) tensors of the template, for "mesh".

    Returns:
        FloatTensor of shape (B, K, n_points // K, d), d = 2 (square) or 3 (sphere, mesh).
    """
    if template == "square":
        return square_samples(batch, n_patches, max(1, n_points // n_patches), generator, device)
    if template in ("sphere", "mesh") and n_patches != 1:
        raise ValueError(f"the {template} template has one patch, got n_patches={n_patches}")
    if template == "sphere":
        return sphere_samples(batch, n_points, generator, device)
    if template == "mesh":
        if mesh is None:
            raise ValueError("the mesh template needs the template mesh (V, F)")
        return mesh_samples(mesh[0], mesh[1], batch, n_points, generator).to(device)
    raise ValueError(f"unknown template {template!r} (expected 'square', 'sphere' or 'mesh')")


def template_grid(
    template: str, n_patches: int, n_points: int, mesh: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Regular evaluation samples of a template, with their triangulation.

    Args:
        template: "square", "sphere" or "mesh".
        n_patches: K (1 for the sphere and the mesh).
        n_points: at least this many samples in all.
        mesh: (V, F) arrays of the template, for "mesh".

    Returns:
        (V, F): V float32 [K, n, d] (d = 2 square, 3 sphere or mesh), F int64 [m, 3] indexing the flat K*n samples.

    Raises ``checks.InputError`` naming ``n_points``, before anything is allocated, when the mesh laid out here could
    not fit in memory (:func:`grid_bytes`)."""
    if template in ("sphere", "mesh") and n_patches != 1:
        raise ValueError(f"the {template} template has one patch, got n_patches={n_patches}")
    if template == "mesh" and mesh is None:
        raise ValueError("the mesh template needs the template mesh (V, F)")
    if template not in ("square", "sphere", "mesh"):
        raise ValueError(f"unknown template {template!r} (expected 'square', 'sphere' or 'mesh')")
    checks.affordable(
        grid_bytes(template, n_patches, n_points, mesh),
        f"a mesh of n_points={n_points} vertices ({template} template"
        f"{f', {n_patches} patches' if template == 'square' else ''})",
    )
    if template == "square":
        rows, cols = grid_shape_for(max(4, math.ceil(n_points / n_patches)))
        return patch_grid(n_patches, rows, cols)
    if template == "sphere":
        V, F = sphere_mesh(n_vertices=max(12, n_points))
        return V[None], F
    return mesh_grid(np.asarray(mesh[0]), np.asarray(mesh[1]), n_points)


def grid_bytes(template: str, n_patches: int, n_points: int, mesh: tuple[np.ndarray, np.ndarray] | None = None) -> int:
    """Bytes a mesh of at least ``n_points`` vertices takes, counted without building it (arguments as
    :func:`template_grid`): the template grid (float32 [n, d]), the decoded vertices (float32 [n, 3]) and the faces
    (int64 [m, 3]). A lower bound -- copies on the way (patch ids, colours, float64 in the input's frame) and the
    decoder's activations (in chunks) are not counted -- so :func:`checks.affordable` refuses only what surely cannot
    fit."""
    d = 2 if template == "square" else 3
    if template == "square":
        rows, cols = grid_shape_for(max(4, math.ceil(n_points / n_patches)))
        n_vertices, n_faces = n_patches * rows * cols, 2 * n_patches * (rows - 1) * (cols - 1)
    elif template == "sphere":
        f = max(1, math.ceil(math.sqrt((max(12, n_points) - 2) / 10.0)))  # as sphere_mesh picks its frequency
        n_vertices, n_faces = 10 * f * f + 2, 20 * f * f
    else:  # midpoint subdivision (mesh_grid): each edge adds a vertex and splits in 2, each face adds 3 edges
        F = np.asarray(mesh[1], np.int64).reshape(-1, 3)
        n_vertices, n_faces = len(mesh[0]), len(F)
        n_edges = len(np.unique(np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0))
        while n_vertices < n_points:
            n_vertices, n_edges, n_faces = n_vertices + n_edges, 2 * n_edges + 3 * n_faces, 4 * n_faces
    return n_vertices * 4 * (d + 3) + n_faces * 8 * 3
