"""Correspondences through the atlas: the paper's section 5.3 ("Shape interpolation", "Finding shape
correspondences") and the supplementary's correspondence figures, plus a measured version on the anny humans.

An AtlasNet decoder maps a template coordinate (patch k, uv) and a shape's latent code z to a point f_k(uv; z).
The same (k, uv) on two shapes' atlases is, by construction, "the same point" of both shapes -- nothing else is
needed to transfer colours or points between shapes, and nothing in training asks for it (Chamfer only).

    latent codes        shape_latents, interpolate_latents, interpolation_meshes
    the atlas as a mesh model.generate_mesh -> models.AtlasMesh (vertices, faces, patch id and template
                        coordinate uv per vertex)
    3D -> atlas         nearest_atlas_coordinates: nearest point of the generated surface, its (patch, coordinate)
    atlas -> 3D         decode_at: evaluate a shape's atlas at arbitrary (patch, coordinate)
    transfers           transfer_points, transfer_colors (+ position_colors, patch_images for pictures)
    measuring           correspondence_errors, vertex_areas, fraction_within, error_summary, random_pairs,
                        nearest_neighbour_correspondences (the baseline)

The measured benchmark on the anny bodies (notebook 05) is the reproduction's:
:mod:`atlasnet_lib.paper.correspondence_benchmark`.

Template coordinates are d-dimensional: uv in [0, 1]^2 for square patches, a unit vector for the sphere, a point
of the template surface for a mesh template (the "1 Ref. Human" row). Points are in each shape's normalised frame.
"""

from __future__ import annotations

import numpy as np
import scipy.spatial
import torch
from scipy.spatial import cKDTree

from . import checks
from .metrics import icp_similarity
from .models import AtlasMesh, PatchDecoder

__all__ = [
    "shape_latents",
    "interpolate_latents",
    "interpolation_meshes",
    "decode_at",
    "nearest_atlas_coordinates",
    "transfer_points",
    "position_colors",
    "transfer_colors",
    "patch_images",
    "project_to_surface",
    "correspondence_errors",
    "vertex_areas",
    "fraction_within",
    "error_summary",
    "random_pairs",
    "nearest_neighbour_correspondences",
    "template_vertex_predictions",
    "pull_colors",
]


# --------------------------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------------------------


def _check_eval(model) -> None:
    if getattr(model, "training", False):
        # Batch-norm in training mode mixes the shapes of a batch: latents would depend on their neighbours.
        raise ValueError("model is in training mode; call model.eval() first (atlasnet_lib.load gives it in eval mode)")


def _latent(latent, model=None) -> torch.Tensor:
    """One latent code as a float32 tensor [1, L]."""
    z = latent.detach() if isinstance(latent, torch.Tensor) else torch.as_tensor(np.asarray(latent))
    z = z.to(torch.float32)
    if z.dim() == 1:
        z = z[None]
    if z.dim() != 2 or z.shape[0] != 1:
        raise ValueError(f"expected one latent code [L] or [1, L], got shape {tuple(z.shape)}")
    dim = getattr(getattr(model, "cfg", None), "latent_dim", None)
    if dim is not None and z.shape[1] != dim:
        raise ValueError(f"latent code has {z.shape[1]} values, the model expects latent_dim={dim}")
    if not torch.isfinite(z).all():
        raise ValueError("latent code contains NaN or Inf")
    return z


# --------------------------------------------------------------------------------------------------------------
# Latent codes and interpolation (paper Figure "Shape interpolation")
# --------------------------------------------------------------------------------------------------------------


@torch.no_grad()
def shape_latents(model, clouds, batch_size: int = 16) -> torch.Tensor:
    """Latent codes [B, L] of point clouds [B, N, 3] (or one cloud [N, 3] -> [1, L]) from the model's encoder.

    Args:
        model: a point-cloud network in eval mode (in training mode, batch-norm would mix the shapes of a batch:
            ``ValueError``).
        clouds: a float tensor or array [B, N, 3] or [N, 3], in the network's normalised frame.
        batch_size: clouds per encoder call.

    Returns:
        A float32 tensor [B, L] on the model's device.
    """
    _check_eval(model)
    x = clouds.detach() if isinstance(clouds, torch.Tensor) else torch.as_tensor(np.asarray(clouds))
    x = x.to(next(model.parameters()).device, torch.float32)
    if x.dim() == 2:
        x = x[None]
    if x.dim() != 3 or x.shape[-1] != 3 or x.shape[1] == 0:
        raise ValueError(f"clouds must be [B, N, 3] or [N, 3] with N > 0, got shape {tuple(x.shape)}")
    return torch.cat([model.encoder(x[s : s + batch_size]) for s in range(0, len(x), batch_size)])


def interpolate_latents(latent_a, latent_b, weights=7) -> torch.Tensor:
    """(1 - w) z_a + w z_b for each weight: [T, L].

    Args:
        latent_a: the code of shape A, [L] or [1, L] (tensor or array).
        latent_b: the code of shape B, the same size.
        weights: a sequence of T weights w, or a count T >= 2 (w evenly spaced from 0 to 1).

    Returns:
        A float32 tensor [T, L], row t the code at weight t.

    Linear, as the paper's "weighted sum of the latent representations of the two extreme shapes".
    """
    za, zb = _latent(latent_a), _latent(latent_b)
    if za.shape != zb.shape:
        raise ValueError(f"latent codes differ in size: {tuple(za.shape)} and {tuple(zb.shape)}")
    if isinstance(weights, (int, np.integer)):
        if weights < 2:
            raise ValueError(f"need at least 2 interpolation steps, got {weights}")
        weights = np.linspace(0.0, 1.0, int(weights))
    w = torch.as_tensor(np.asarray(weights, np.float32)).reshape(-1, 1).to(za.device)
    if w.numel() == 0 or not torch.isfinite(w).all():
        raise ValueError("interpolation weights must be a non-empty sequence of finite numbers")
    return (1 - w) * za + w * zb


def interpolation_meshes(model, latent_a, latent_b, weights=7, n_points: int = 2500) -> list[AtlasMesh]:
    """The generated surface at each interpolated latent code (:func:`interpolate_latents`), one mesh per weight.

    Args:
        model: an AtlasNet in eval mode.
        latent_a, latent_b: the two codes, [L] or [1, L].
        weights: as :func:`interpolate_latents`: a sequence of weights, or a count.
        n_points: the least number of vertices of each mesh (:meth:`AtlasNet.generate_mesh`).

    Returns:
        A list of :class:`~atlasnet_lib.models.AtlasMesh`, one per weight. All share one template grid, so vertex j
        of every mesh has the same (patch, uv) and ``patch_ids`` colour them consistently.
    """
    return [model.generate_mesh(z, n_points) for z in interpolate_latents(latent_a, latent_b, weights)]


# --------------------------------------------------------------------------------------------------------------
# The atlas, forwards and backwards
# --------------------------------------------------------------------------------------------------------------


def _single_patch_decoders(model) -> list | None:
    """One-patch copies of an AtlasNet's PatchDecoder (same weights), so a point costs one patch MLP, not K.

    None when the model's decoder is not a PatchDecoder (then :func:`decode_at` pads instead)."""
    decoder = getattr(model, "decoder", None)
    if not isinstance(decoder, PatchDecoder) or decoder.n_patches == 1:
        return None
    cfg, K = model.cfg, decoder.n_patches
    device = next(decoder.parameters()).device
    state = decoder.state_dict()
    copies = []
    for k in range(K):
        one = PatchDecoder.from_config(cfg, n_patches=1)
        # Per-patch tensors are [K, ...] (weights, biases) or [K * width] (batch-norm): slice patch k of each.
        one.load_state_dict(
            {
                name: t
                if t.dim() == 0
                else t.reshape(K, -1)[k].reshape(1, *t.shape[1:])
                if t.shape[0] == K
                else t.reshape(K, -1)[k]
                for name, t in state.items()
            }
        )
        copies.append(one.to(device).eval())
    return copies


@torch.no_grad()
def decode_at(model, latent, patch_ids, coords) -> np.ndarray:
    """Points [N, 3] of one shape's atlas at template coordinates ``coords`` [N, d] on patches ``patch_ids`` [N].

    Args:
        model: an AtlasNet in eval mode.
        latent: the shape's code, [L] or [1, L].
        patch_ids: integer array [N], values in [0, K).
        coords: float array [N, d] of template coordinates (d = ``model.cfg.template_dim``: uv in [0, 1]^2, a unit
            vector for the sphere, a template point for a mesh template).

    Returns:
        float32 array [N, 3]: the decoded points, in the shape's normalised frame, row i at (patch_ids[i],
        coords[i]).

    In eval mode each point's output depends on its own coordinate only. Points are grouped by patch; an AtlasNet
    PatchDecoder runs each group through that patch's MLP alone, any other decoder gets every patch padded to the
    largest group (``decode`` evaluates all K patches on equally many samples).
    """
    _check_eval(model)
    device = next(model.parameters()).device
    z = _latent(latent, model).to(device)
    K, d = model.cfg.n_patches, model.cfg.template_dim
    coords = checks.points(coords, "decode_at: coords", dims=d, min_count=0)
    coords = coords.astype(np.float32)
    patch_ids = np.asarray(patch_ids)
    if patch_ids.shape != (len(coords),):
        raise ValueError(f"patch_ids must be [N] = [{len(coords)}], got shape {patch_ids.shape}")
    if len(coords) == 0:
        return np.zeros((0, 3), np.float32)
    if not np.issubdtype(patch_ids.dtype, np.integer) or patch_ids.min() < 0 or patch_ids.max() >= K:
        raise ValueError(f"patch_ids must be integers in [0, {K}), got values {patch_ids.min()}..{patch_ids.max()}")
    points = np.empty((len(coords), 3), np.float32)
    singles = _single_patch_decoders(model)
    if singles is not None:
        for k in np.unique(patch_ids):
            rows = np.flatnonzero(patch_ids == k)
            points[rows] = singles[k](torch.from_numpy(coords[rows]).to(device)[None, None], z)[0, 0].cpu().numpy()
        return points
    order = np.argsort(patch_ids, kind="stable")
    counts = np.bincount(patch_ids, minlength=K)
    slot = np.arange(len(order)) - np.repeat(np.cumsum(counts) - counts, counts)  # position within its patch
    samples = np.zeros((K, counts.max(), d), np.float32)
    samples[patch_ids[order], slot] = coords[order]
    out = model.decode(z, torch.from_numpy(samples).to(device)[None])[0].cpu().numpy()  # [K, Pmax, 3]
    points[order] = out[patch_ids[order], slot]
    return points


def nearest_atlas_coordinates(mesh: AtlasMesh, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each point [N, 3]: the nearest point of the generated surface ``mesh`` (exact point-to-triangle,
    libigl's AABB tree), and its template coordinate, interpolated barycentrically within that triangle.

    Returns (patch_ids [N] int64, coords [N, d] float32, squared distance to the surface [N]). On a sphere
    template the interpolated coordinate is pushed back onto the unit sphere; a mesh template's triangles are
    the template's own, so the interpolated point already lies on it."""
    # imported here, not at the top: libigl is slow to import, and loaded on first use
    import igl

    P = checks.points(points, "points")
    V = np.asarray(mesh.vertices, np.float64)
    F = np.asarray(mesh.faces, np.int64)
    sq, tri, closest = igl.point_mesh_squared_distance(P, V, F)
    corners = F[tri]
    bary = igl.barycentric_coordinates(closest, V[corners[:, 0]], V[corners[:, 1]], V[corners[:, 2]])
    # Degenerate generated triangles (a collapsed patch) give non-finite weights: fall back to the nearest corner.
    bad = ~np.isfinite(bary).all(1)
    if bad.any():
        d2 = ((V[corners[bad]] - closest[bad, None]) ** 2).sum(-1)
        bary[bad] = np.eye(3)[d2.argmin(1)]
    bary = np.clip(bary, 0.0, None)
    bary /= bary.sum(1, keepdims=True)
    coords = (np.asarray(mesh.uv, np.float64)[corners] * bary[..., None]).sum(1)
    if mesh.template == "sphere":
        coords /= np.linalg.norm(coords, axis=1, keepdims=True).clip(1e-12)
    return np.asarray(mesh.patch_ids)[corners[:, 0]].astype(np.int64), coords.astype(np.float32), sq


def transfer_points(
    model, latent_a, latent_b, points_a, n_points: int = 10_000, mesh_a: AtlasMesh | None = None
) -> np.ndarray:
    """Where points of shape A land on shape B through the atlas: [N, 3] on B.

    Each point goes to the nearest point of A's generated surface, to its (patch, coordinate)
    (:func:`nearest_atlas_coordinates`), then to B's atlas at that coordinate (:func:`decode_at`).

    Args:
        model: an AtlasNet in eval mode.
        latent_a, latent_b: the codes of A and B, [L] or [1, L].
        points_a: points [N, 3] on or near shape A, in A's normalised frame.
        n_points: the least number of vertices of A's generated mesh.
        mesh_a: A's generated mesh if already made (then ``n_points`` is not used).

    Returns:
        float32 array [N, 3] in B's normalised frame, row i the image of ``points_a[i]``.
    """
    mesh_a = model.generate_mesh(latent_a, n_points) if mesh_a is None else mesh_a
    patch_ids, coords, _ = nearest_atlas_coordinates(mesh_a, points_a)
    return decode_at(model, latent_b, patch_ids, coords)


# --------------------------------------------------------------------------------------------------------------
# Colour transfer (paper Figure "Shape correspondences", supplementary figures)
# --------------------------------------------------------------------------------------------------------------


def position_colors(points, mode: str = "distance", cmap: str = "jet") -> np.ndarray:
    """RGB in [0, 1] [N, 3], a smooth function of the 3D position of each point [N, 3].

    Args:
        points: float array [N, 3].
        mode: ``"distance"``: the distance to the points' centre of gravity, scaled to [0, 1], through ``cmap``
            (the supplementary's colouring); ``"position"``: x, y, z rescaled to the bounding box as R, G, B (the
            main paper's "according to its 3D position").
        cmap: a matplotlib colormap name, for ``"distance"``.

    Returns:
        float array [N, 3] of RGB in [0, 1].
    """
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    import matplotlib

    P = checks.points(points, "points")
    if mode == "distance":
        r = np.linalg.norm(P - P.mean(0), axis=1)
        return matplotlib.colormaps[cmap](r / max(r.max(), 1e-12))[:, :3]
    if mode == "position":
        lo, hi = P.min(0), P.max(0)
        return (P - lo) / np.maximum(hi - lo, 1e-12)
    raise ValueError(f"mode must be 'distance' or 'position', got {mode!r}")


def transfer_colors(
    model, latent_ref, latents, n_points: int = 2500, mode: str = "distance"
) -> tuple[AtlasMesh, np.ndarray, list[AtlasMesh]]:
    """Colour the reference shape's generated surface by ``position_colors`` and push the colours to other shapes.

    The colour of vertex j is a colour of the template point (patch, uv) of vertex j (the pull-back to the atlas);
    every shape is generated on the same template grid, so vertex j of every other mesh receives that colour.

    Args:
        model: an AtlasNet in eval mode.
        latent_ref: the reference shape's code, [L] or [1, L].
        latents: the other shapes' codes, [S, L] (or one code [L]).
        n_points: the least number of vertices of every mesh.
        mode: the colouring of :func:`position_colors`.

    Returns:
        (reference mesh, colours [n, 3] in [0, 1] per template grid vertex, list of the S other meshes).
    """
    ref = model.generate_mesh(latent_ref, n_points)
    colors = position_colors(ref.vertices, mode)
    latents = latents if isinstance(latents, torch.Tensor) else torch.as_tensor(np.asarray(latents))
    if latents.dim() == 1:
        latents = latents[None]
    return ref, colors, [model.generate_mesh(z, n_points) for z in latents]


def patch_images(mesh: AtlasMesh, values: np.ndarray) -> np.ndarray:
    """Per-vertex values [n, c] of a square-patch atlas as K images [K, rows, cols, c] (row = v, column = u), to
    draw the atlas itself: the template squares coloured by what they carry."""
    if mesh.template != "square":
        raise ValueError(f"patch_images needs square patches, this atlas has a {mesh.template} template")
    values = np.asarray(values)
    if len(values) != len(mesh.vertices):
        raise ValueError(f"values has {len(values)} rows for {len(mesh.vertices)} vertices")
    K = int(mesh.patch_ids.max()) + 1
    first = mesh.uv[mesh.patch_ids == 0]
    rows, cols = len(np.unique(first[:, 1])), len(np.unique(first[:, 0]))
    return values.reshape(K, rows, cols, *values.shape[1:])  # square_grid's row-major vertex order


# --------------------------------------------------------------------------------------------------------------
# Measuring correspondences against ground truth
# --------------------------------------------------------------------------------------------------------------


def project_to_surface(points, V, F) -> np.ndarray:
    """Nearest point of the mesh (V, F) to each point: float64 array [N, 3] (exact, libigl).

    Args:
        points: float array [N, 3].
        V: the mesh's vertices [n, 3].
        F: its triangles [m, 3], integer indices into V.
    """
    # imported here, not at the top: libigl is slow to import, and loaded on first use
    import igl

    P = checks.points(points, "points")
    V, F = checks.mesh(V, F)
    return igl.point_mesh_squared_distance(P, V, F)[2]


def correspondence_errors(predicted, truth) -> np.ndarray:
    """Euclidean distance [N] between each predicted position and the true corresponding point."""
    p, t = checks.points(predicted, "predicted"), checks.points(truth, "truth")
    if p.shape != t.shape:
        raise ValueError(
            f"predicted and truth must have the same shape (one prediction per true point), got {p.shape} and {t.shape}"
        )
    return np.linalg.norm(p - t, axis=1)


def vertex_areas(V, F) -> np.ndarray:
    """Area attached to each vertex [n]: a third of each incident triangle's area (sums to the surface area).

    Weights for summaries that count surface rather than vertices: a body mesh puts a fifth of its vertices on the
    hands, a few percent of its area."""
    V = checks.points(V, "V")
    F = checks.faces(F, len(V), "F", allow_empty=True)
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    out = np.zeros(len(V))
    np.add.at(out, F.ravel(), np.repeat(area / 3.0, 3))
    return out


def _weights_like(weights, e: np.ndarray) -> np.ndarray:
    w = np.asarray(weights, np.float64)
    if w.shape != e.shape:
        raise ValueError(f"weights must have the errors' shape {e.shape}, got {w.shape}")
    if not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise ValueError("weights must be finite, non-negative and not all zero")
    return w


def fraction_within(errors, thresholds, weights=None) -> np.ndarray:
    """Fraction of errors <= each threshold: the "% of correspondences within r" curve.

    Args:
        errors: any non-empty array of finite distances (e.g. :func:`correspondence_errors`).
        thresholds: a threshold r or an array of them, in the errors' units.
        weights: None, or non-negative weights of the errors' shape (e.g. :func:`vertex_areas`): the weighted
            fraction.

    Returns:
        float array of the thresholds' shape, values in [0, 1].
    """
    e = np.asarray(errors, np.float64)
    if e.size == 0 or not np.isfinite(e).all():
        raise ValueError("errors must be a non-empty array of finite numbers")
    t = np.asarray(thresholds, np.float64)
    if weights is None:
        return np.searchsorted(np.sort(e.ravel()), t, side="right") / e.size
    w = _weights_like(weights, e).ravel()
    order = np.argsort(e.ravel())
    cumulative = np.concatenate([[0.0], np.cumsum(w[order])]) / w.sum()
    return cumulative[np.searchsorted(e.ravel()[order], t, side="right")]


def error_summary(errors, weights=None) -> dict:
    """Statistics of errors [n_pairs, n_vertices]: over all vertices pooled (mean, median, 90th and 95th
    percentile) and over pairs (mean of the per-pair means, and the best / median / worst pair's mean). With
    ``weights`` of the same shape (e.g. vertex areas), also the weighted mean ``"weighted_mean"``."""
    e = np.asarray(errors, np.float64)
    if e.ndim != 2 or e.size == 0:
        raise ValueError(f"errors must be [n_pairs, n_vertices], got shape {e.shape}")
    per_pair = e.mean(1)
    out = {
        "mean": float(e.mean()),
        "median": float(np.median(e)),
        "p90": float(np.percentile(e, 90)),
        "p95": float(np.percentile(e, 95)),
        "pair_best": float(per_pair.min()),
        "pair_median": float(np.median(per_pair)),
        "pair_worst": float(per_pair.max()),
        "n_pairs": int(e.shape[0]),
        "n_vertices": int(e.shape[1]),
    }
    if weights is not None:
        w = _weights_like(weights, e)
        out["weighted_mean"] = float((w * e).sum() / w.sum())
    return out


def random_pairs(n_shapes: int, n_pairs: int, seed: int = 0) -> list[tuple[int, int]]:
    """``n_pairs`` distinct ordered pairs (a, b), a != b, of shape indices in [0, ``n_shapes``), drawn uniformly
    without replacement from the n_shapes * (n_shapes - 1) of them with NumPy's generator seeded by ``seed``."""
    if n_shapes < 2:
        raise ValueError(f"need at least 2 shapes to make pairs, got {n_shapes}")
    total = n_shapes * (n_shapes - 1)
    if not 1 <= n_pairs <= total:
        raise ValueError(f"n_pairs must be in 1..{total} for {n_shapes} shapes, got {n_pairs}")
    flat = np.random.default_rng(seed).choice(total, n_pairs, replace=False)
    a, r = np.divmod(flat, n_shapes - 1)
    return [(int(i), int(j + (j >= i))) for i, j in zip(a, r)]


def nearest_neighbour_correspondences(
    V_a, V_b, align: str = "similarity", n_icp_points: int = 2000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """The baseline: align A's points to B's, then match each point of A to its nearest point of B.

    Args:
        V_a: shape A's points [N_a, 3].
        V_b: shape B's points [N_b, 3], in the same units.
        align: ``"similarity"``: the project's similarity ICP (:func:`atlasnet_lib.metrics.icp_similarity`), from
            the identity, on ``n_icp_points`` random points of each; ``"none"``: the points as they are.
        n_icp_points: points of each shape the ICP uses.
        seed: seeds the ICP's choice of points.

    Returns:
        (index into V_b [N_a] int, the 4x4 float64 alignment applied to A: homogeneous, A's points as column
        vectors).
    """
    A, B = checks.points(V_a, "V_a"), checks.points(V_b, "V_b")
    M = np.eye(4)
    if align == "similarity":
        rng = np.random.default_rng(seed)
        pick = lambda X: X[rng.choice(len(X), min(n_icp_points, len(X)), replace=False)]
        _, M = icp_similarity(pick(A), pick(B))
    elif align != "none":
        raise ValueError(f"align must be 'similarity' or 'none', got {align!r}")
    _, index = scipy.spatial.cKDTree(B).query(A @ M[:3, :3].T + M[:3, 3])
    return index, M


def template_vertex_predictions(model, latent) -> np.ndarray:
    """A mesh template's vertices carried to a shape by its atlas: [n_template_vertices, 3]. Meaningful as a
    correspondence only when the template shares the shapes' topology -- here the "1 Ref. Human" template is anny's
    reference body, so its vertex i is every body's vertex i (3D-CODED's use of a template, Groueix et al. 2018)."""
    if model.cfg.template != "mesh":
        raise ValueError(f"template_vertex_predictions needs a mesh template, this model's is {model.cfg.template!r}")
    T = model.template_V.cpu().numpy()
    return decode_at(model, latent, np.zeros(len(T), np.int64), T)


# --------------------------------------------------------------------------------------------------------------
# Showing predicted correspondences as colours
# --------------------------------------------------------------------------------------------------------------


def pull_colors(colors_a, predicted_a, vertices_b) -> np.ndarray:
    """Colours [M, c] of shape B's vertices taken from shape A through predicted correspondences.

    Vertex j of B gets the colour of the A point whose prediction on B lies nearest to it.

    Args:
        colors_a: one colour per A point, [N, c] (e.g. :func:`position_colors`).
        predicted_a: where each A point lands on B, [N, 3] (e.g. :func:`transfer_points`).
        vertices_b: B's vertices [M, 3], in the frame of ``predicted_a``.

    Returns:
        array [M, c] of the dtype of ``colors_a``.

    Pulled rather than pushed so that every vertex of B is coloured, also where no prediction lands: a method
    that piles A's points onto one part of B shows that part's colours spreading.
    """
    pred = checks.points(predicted_a, "pull_colors: predicted_a")
    B = checks.points(vertices_b, "pull_colors: vertices_b")
    colors = np.asarray(colors_a)
    if len(colors) != len(pred):
        raise checks.InputError(
            f"pull_colors: colors_a has {len(colors)} rows for {len(pred)} predicted points (one colour per point of A)"
        )
    return colors[cKDTree(pred).query(B)[1]]
