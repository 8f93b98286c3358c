"""The learned atlas as a texture atlas (paper section 5.3, "Mesh parameterization"): measure its distortion, lower
it with SLIM, compare with xatlas, export a textured GLB.

Each AtlasNet patch maps the unit square into 3D, so a mesh made from the regular template grid comes with a UV
coordinate per vertex: the grid point it was decoded from. That map is bijective per patch (the grid triangles do
not overlap in the square), which is all a texture atlas needs.

Distortion (the paper names E_a and E_s but gives no formulas; these are ours). For a triangle ``t`` let ``J_t`` be
the 2 x 2 Jacobian of the affine map from the 3D triangle (in an orthonormal frame of its plane) to its UV triangle,
and ``s1 >= s2 >= 0`` its singular values. Then

    area distortion     e_a(t) = max(s1 s2, 1 / (s1 s2))          (UV area / 3D area, or its inverse)
    stretch             e_s(t) = s1 / s2                           (aspect ratio of the image of a small circle)
    symmetric Dirichlet e_d(t) = (s1^2 + s1^-2 + s2^2 + s2^-2) / 4  (the energy SLIM minimises, >= 1)

All three equal 1 exactly for an isometric triangle and are symmetric in the direction of the map (the UV -> 3D map
has singular values 1/s2, 1/s1, which gives the same e_a and e_s). ``E_a``, ``E_s``, ``E_d`` are their means
weighted by 3D triangle area. A texture atlas can be scaled freely, so before measuring, the UV layout is
multiplied by the one factor that makes its total UV area equal the total 3D area; without that, e_a would mostly
measure the arbitrary size of the UV square.

Flips: a triangle is flipped when its signed UV area (counter-clockwise positive, vertex order of ``F``) is <= 0.
Degenerate 3D triangles (height below ``DEGENERATE_TOL`` times their longest edge: collapsed to rounding noise of
the float32 decoder output) have no meaningful Jacobian; they are excluded from every measure, counted, and left
out of SLIM's energy. UV triangles of exactly zero area (infinite distortion) are counted as ``collapsed`` and left
out of the means too. A chart whose triangles are all flipped is *mirrored* (a reflection: an isometry, the texture
reads mirror-wise; xatlas produces such charts), which is told apart from triangles folded over inside a chart.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xatlas
from PIL import Image
from scipy.sparse import coo_matrix

from . import checks
from .files import atomic_write

__all__ = [
    "DEGENERATE_TOL",
    "Distortion",
    "SlimResult",
    "Parameterization",
    "check_mesh_uv",
    "triangle_jacobians",
    "degenerate_faces",
    "flipped_faces",
    "distortion",
    "chart_of_faces",
    "chart_outlines",
    "scale_charts_to_area",
    "slim_charts",
    "pack_charts",
    "xatlas_atlas",
    "parameterize_atlas",
    "LAYOUT_LABELS",
    "format_layout_table",
    "distortion_colors",
    "checker_texture",
    "textured_mesh",
    "save_textured_glb",
    "load_textured_glb",
]

# float32 decoder output carries ~6e-8 relative rounding: a triangle thinner than 1e-6 of its longest edge is flat
# to within that noise, its Jacobian meaningless.
DEGENERATE_TOL = 1e-6

# The four layouts of :func:`parameterize_atlas`, as figures and tables name them.
LAYOUT_LABELS = {
    "atlasnet": "AtlasNet (equal tiles)",
    "atlasnet_scaled": "AtlasNet, charts scaled",
    "slim": "after SLIM",
    "xatlas": "xatlas",
}


def check_mesh_uv(V, F, UV=None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(V, F, UV) checked and converted: V [n, 3] float64, F [m, 3] int64 in [0, n), UV [n, 2] float64 or None.

    Args:
        V: vertices [n, 3], finite numbers.
        F: triangles [m, 3], integer indices into V.
        UV: one UV coordinate per vertex [n, 2], finite; None skips it.

    Anything else raises ``checks.InputError`` (a ValueError) naming the array and the problem.
    """
    V, F = checks.mesh(V, F)
    if UV is not None:
        UV = checks.points(UV, "UV", dims=2)
        if len(UV) != len(V):
            raise checks.InputError(f"UV must be [n, 2] with one row per vertex (n = {len(V)}), got {len(UV)} rows")
    return V, F, UV


def _frames(V, F):
    """Per triangle: 3D edge matrix P [m, 2, 2] (columns = edges 0->1, 0->2 in an orthonormal frame of the
    triangle's plane, det P = twice the 3D area >= 0) and the longest edge length."""
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    l1 = np.linalg.norm(e1, axis=1)
    cross = np.linalg.norm(np.cross(e1, e2), axis=1)
    longest = np.max(np.stack([l1, np.linalg.norm(e2, axis=1), np.linalg.norm(e2 - e1, axis=1)]), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        x = e1 / l1[:, None]
        along = np.einsum("ij,ij->i", e2, x)
    P = np.zeros((len(F), 2, 2))
    P[:, 0, 0] = l1
    P[:, 0, 1] = along
    P[:, 1, 1] = cross / np.where(l1 > 0, l1, 1.0)  # height of vertex 2 over edge 0->1
    return P, cross, longest


def degenerate_faces(V, F, tol: float = DEGENERATE_TOL) -> np.ndarray:
    """bool [m]: 3D triangles whose height is below ``tol`` x their longest edge (zero-length edges included).

    Args:
        V: vertices [n, 3].
        F: triangles [m, 3], indices into V.
        tol: the height, as a fraction of the longest edge, below which a triangle is degenerate
            (``DEGENERATE_TOL``: the rounding noise of float32 decoder output).
    """
    V, F, _ = check_mesh_uv(V, F)
    _, double_area, longest = _frames(V, F)
    return ~(double_area > tol * longest**2)


def signed_uv_area(F, UV) -> np.ndarray:
    """Signed UV area per triangle, counter-clockwise positive."""
    a, b, c = UV[F[:, 0]], UV[F[:, 1]], UV[F[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def flipped_faces(F, UV) -> np.ndarray:
    """bool [m]: triangles whose signed UV area is <= 0 (clockwise or collapsed in the UV plane)."""
    UV = checks.points(UV, "UV", dims=2, min_count=0)
    F = checks.faces(F, len(UV), "F", allow_empty=True)
    return ~(signed_uv_area(F, UV) > 0)


def triangle_jacobians(V, F, UV) -> np.ndarray:
    """J [m, 2, 2] float64 of the 3D -> UV map per triangle.

    Args:
        V: vertices [n, 3]; each triangle's 3D side is taken in an orthonormal frame of its plane.
        F: triangles [m, 3], indices into V.
        UV: UV coordinates [n, 2], as laid out (no area normalisation).

    Returns:
        float64 array [m, 2, 2]: det J = UV area / 3D area, negative when flipped; NaN for degenerate 3D triangles
        (:func:`degenerate_faces` at ``DEGENERATE_TOL``).
    """
    V, F, UV = check_mesh_uv(V, F, UV)
    P, double_area, longest = _frames(V, F)
    Q = np.stack([UV[F[:, 1]] - UV[F[:, 0]], UV[F[:, 2]] - UV[F[:, 0]]], axis=2)  # columns = UV edges
    J = np.full((len(F), 2, 2), np.nan)
    ok = double_area > DEGENERATE_TOL * longest**2
    J[ok] = Q[ok] @ np.linalg.inv(P[ok])
    return J


@dataclass
class Distortion:
    """Per-triangle singular values and the area-weighted energies of one UV layout (see the module docstring)."""

    sigma: np.ndarray  # [m, 2] s1 >= s2 of the 3D -> UV Jacobian after the area normalisation (NaN: degenerate)
    area: np.ndarray  # [m] 3D triangle areas
    flipped: np.ndarray  # [m] bool, signed UV area <= 0
    degenerate: np.ndarray  # [m] bool, 3D triangle collapsed: excluded from the energies
    collapsed: np.ndarray  # [m] bool, UV triangle of zero area (3D one fine): excluded from the energies
    uv_scale: float  # factor applied to UV so that total UV area = total 3D area
    E_a: float
    E_s: float
    E_d: float

    @property
    def area_distortion(self) -> np.ndarray:
        """e_a per triangle (NaN where degenerate)."""
        det = self.sigma[:, 0] * self.sigma[:, 1]
        with np.errstate(divide="ignore"):
            return np.maximum(det, 1.0 / det)

    @property
    def stretch(self) -> np.ndarray:
        """e_s = s1 / s2 per triangle (inf where the UV triangle collapsed, NaN where the 3D one did)."""
        with np.errstate(divide="ignore"):
            return self.sigma[:, 0] / self.sigma[:, 1]

    @property
    def n_flipped(self) -> int:
        """Number of flipped triangles among the non-degenerate ones."""
        return int((self.flipped & ~self.degenerate).sum())

    @property
    def n_degenerate(self) -> int:
        """Number of degenerate 3D triangles (left out of every measure)."""
        return int(self.degenerate.sum())

    @property
    def n_collapsed(self) -> int:
        """Number of UV triangles of zero area whose 3D triangle is fine (left out of the means)."""
        return int(self.collapsed.sum())

    def mirrored_charts(self, chart: np.ndarray) -> np.ndarray:
        """Chart ids whose UV orientation is reversed as a whole (negative total signed area): a reflection, an
        isometry that only mirrors the texture, unlike a triangle that folds over inside its chart."""
        chart = np.asarray(chart)
        if chart.shape != self.flipped.shape:
            raise ValueError(f"chart must give one id per face ({len(self.flipped)}), got shape {chart.shape}")
        ok = ~self.degenerate
        ids = np.unique(chart)
        flipped_share = np.array(
            [self.flipped[ok & (chart == c)].mean() if (ok & (chart == c)).any() else 0.0 for c in ids]
        )
        return ids[flipped_share > 0.5]

    def n_folded(self, chart: np.ndarray) -> int:
        """Triangles oriented against their own chart (flips that are not a whole-chart mirror)."""
        mirrored = np.isin(np.asarray(chart), self.mirrored_charts(chart))
        return int((~self.degenerate & (self.flipped != mirrored)).sum())

    def summary(self) -> dict:
        """The layout's figures as plain values: ``E_a``, ``E_s``, ``E_d`` and the counts ``flipped``,
        ``degenerate``, ``collapsed`` and ``faces``."""
        return {
            "E_a": self.E_a,
            "E_s": self.E_s,
            "E_d": self.E_d,
            "flipped": self.n_flipped,
            "degenerate": self.n_degenerate,
            "collapsed": self.n_collapsed,
            "faces": len(self.area),
        }


def distortion(V, F, UV, tol: float = DEGENERATE_TOL) -> Distortion:
    """E_a, E_s, E_d and the per-triangle singular values of the UV layout ``UV`` of mesh (V, F).

    UV is first scaled so its total area (absolute, over the non-degenerate triangles) equals their total 3D area
    (see the module docstring).

    Args:
        V: vertices [n, 3].
        F: triangles [m, 3], indices into V, counter-clockwise for a positive UV area.
        UV: UV coordinates [n, 2].
        tol: the degeneracy threshold of :func:`degenerate_faces`.

    Returns:
        A :class:`Distortion`. ``ValueError`` when every triangle is degenerate or the layout has no area.
    """
    V, F, UV = check_mesh_uv(V, F, UV)
    P, double_area, longest = _frames(V, F)
    degenerate = ~(double_area > tol * longest**2)
    ok = ~degenerate
    if not ok.any():
        raise ValueError(f"all {len(F)} triangles are degenerate in 3D: nothing to measure")
    signed = signed_uv_area(F, UV)
    area = double_area / 2
    uv_area = np.abs(signed[ok]).sum()
    if not uv_area > 0:
        raise ValueError(f"the UV layout has zero total area (all {int(ok.sum())} UV triangles collapsed)")
    scale = float(np.sqrt(area[ok].sum() / uv_area))
    Q = scale * np.stack([UV[F[:, 1]] - UV[F[:, 0]], UV[F[:, 2]] - UV[F[:, 0]]], axis=2)
    sigma = np.full((len(F), 2), np.nan)
    sigma[ok] = np.linalg.svd(Q[ok] @ np.linalg.inv(P[ok]), compute_uv=False)
    # A UV triangle of exactly zero area (float32 UVs of a tiny triangle can round so) has infinite distortion:
    # counted as `collapsed` and flipped, left out of the means so that one texel-sized triangle does not make
    # them infinite.
    collapsed = ok & ~(np.abs(signed) > 0)
    use = ok & ~collapsed
    s1, s2 = sigma[use, 0], sigma[use, 1]
    w = area[use] / area[use].sum()
    e_a = np.maximum(s1 * s2, 1.0 / (s1 * s2))
    e_s = s1 / s2
    e_d = (s1**2 + s2**2 + s1**-2.0 + s2**-2.0) / 4
    return Distortion(
        sigma=sigma,
        area=area,
        flipped=~(signed > 0),
        degenerate=degenerate,
        collapsed=collapsed,
        uv_scale=scale,
        E_a=float(w @ e_a),
        E_s=float(w @ e_s),
        E_d=float(w @ e_d),
    )


def chart_of_faces(F, n_vertices: int | None = None) -> np.ndarray:
    """Chart id per face [m]: connected components of the faces through shared vertices (the AtlasNet patches of a
    grid mesh, xatlas's charts of its split mesh), numbered by first face."""
    # imported here, not at the top: scipy's graph module is slow to import, and needed only for textures
    from scipy.sparse.csgraph import connected_components

    F = np.asarray(F, np.int64)
    n = int(F.max()) + 1 if n_vertices is None else n_vertices
    rows = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    cols = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    face_label = labels[F[:, 0]]
    _, first, inverse = np.unique(face_label, return_index=True, return_inverse=True)
    return np.argsort(np.argsort(first))[inverse]


def chart_outlines(UV, F) -> np.ndarray:
    """The charts' outlines as segments [k, 2, 2] of UV (for ``matplotlib.collections.LineCollection``): the edges
    of F used by one triangle only, i.e. every chart's boundary (and the rim of any hole)."""
    UV = checks.points(UV, "chart_outlines: UV", dims=2)
    F = checks.faces(F, len(UV), "chart_outlines: F")
    edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    unique, count = np.unique(edges, axis=0, return_counts=True)
    return UV[unique[count == 1]]


def _check_charts(F, chart) -> np.ndarray:
    chart = np.asarray(chart)
    if chart.shape != (len(F),):
        raise ValueError(f"chart must give one id per face ({len(F)}), got shape {chart.shape}")
    owner = np.full(int(F.max()) + 1, -1, np.int64)
    owner[F.ravel()] = np.repeat(chart, 3)
    if (owner[F] != chart[:, None]).any():
        raise ValueError("charts share vertices: give each chart its own vertices (split the seams first)")
    return chart


def scale_charts_to_area(V, F, UV, chart: np.ndarray) -> np.ndarray:
    """UV [n, 2] with every chart scaled about its centroid so its UV area equals its 3D area.

    The free per-chart scale a packer would choose; it changes E_a across charts, not inside them.

    Args:
        V: vertices [n, 3].
        F: triangles [m, 3], indices into V.
        UV: UV coordinates [n, 2].
        chart: chart id per face [m]; charts must not share vertices (``ValueError`` otherwise).

    Returns:
        float64 array [n, 2]. A chart with no measurable UV area is left as it is.
    """
    V, F, UV = check_mesh_uv(V, F, UV)
    chart = _check_charts(F, chart)
    out = UV.copy()
    ok = ~degenerate_faces(V, F)
    area3 = _frames(V, F)[1] / 2
    uv_area = np.abs(signed_uv_area(F, UV))
    for c in np.unique(chart):
        verts = np.unique(F[chart == c])
        sel = (chart == c) & ok
        if not uv_area[sel].sum() > 0:
            continue  # nothing measurable in this chart: leave it as it is
        s = np.sqrt(area3[sel].sum() / uv_area[sel].sum())
        centre = UV[verts].mean(0)
        out[verts] = centre + s * (UV[verts] - centre)
    return out


def _dirichlet_energy(V, F, tol: float = DEGENERATE_TOL):
    """``UV -> distortion(V, F, UV, tol).E_d`` (equal up to rounding) for the many layouts of one SLIM run: the same
    area normalisation and the same triangles left out (degenerate in 3D, collapsed in UV), but the 3D frames are
    inverted once and the singular values never formed: ``s1^2 + s2^2 = |J|_F^2`` and ``s1^-2 + s2^-2 = |J|_F^2 /
    det(J)^2``. The energy is measured after every SLIM iteration, so this is kept cheap: :func:`distortion` would
    recompute the frames, their inverses and an SVD per triangle each time."""
    P, double_area, longest = _frames(V, F)
    ok = double_area > tol * longest**2
    if not ok.any():
        raise ValueError(f"all {len(F)} triangles are degenerate in 3D: nothing to measure")
    F, area = F[ok], double_area[ok] / 2
    P_inv, total = np.linalg.inv(P[ok]), area.sum()

    def energy(UV) -> float:
        a, b, c = UV[F[:, 0]], UV[F[:, 1]], UV[F[:, 2]]
        Q = np.stack([b - a, c - a], axis=2)  # columns = UV edges
        signed = 0.5 * (Q[:, 0, 0] * Q[:, 1, 1] - Q[:, 1, 0] * Q[:, 0, 1])
        uv_area = np.abs(signed).sum()
        if not uv_area > 0:
            raise ValueError(f"the UV layout has zero total area (all {len(F)} UV triangles collapsed)")
        scale2 = total / uv_area  # the area normalisation's factor, squared
        J = Q @ P_inv
        use = np.abs(signed) > 0
        fro = np.einsum("ijk,ijk->i", J[use], J[use])
        det = J[use, 0, 0] * J[use, 1, 1] - J[use, 0, 1] * J[use, 1, 0]
        e_d = (scale2 * fro + fro / (scale2 * det**2)) / 4
        return float(area[use] @ e_d / area[use].sum())

    return energy


@dataclass
class SlimResult:
    """What :func:`slim_charts` returns: the optimised UV and, per chart, the iterations and energy history."""

    uv: np.ndarray  # [n, 2] optimised UV (each chart at the scale of its 3D surface)
    iterations: list[int]  # SLIM iterations run per chart
    energy: list[list[float]]  # E_d per iteration per chart (index 0 = initial)
    seconds: float = 0.0  # wall time of the SLIM loop over the charts


def slim_charts(
    V,
    F,
    UV,
    chart: np.ndarray | None = None,
    max_iterations: int = 100,
    rel_tol: float = 1e-5,
    tol: float = DEGENERATE_TOL,
    progress=None,
) -> SlimResult:
    """Minimise the symmetric Dirichlet energy of each chart independently with libigl's SLIM (Rabinovich et al.
    2017), starting from ``UV``; returns a :class:`SlimResult`.

    Each chart is first scaled to its 3D area (the energy is not scale invariant, and this is SLIM's isometric
    optimum scale up to rounding), then iterated until the energy drops by less than ``rel_tol`` (relative) in one
    iteration, at most ``max_iterations``. No vertex is pinned: the energy fixes the scale, position and rotation
    do not matter. Degenerate 3D triangles are left out of the energy; vertices used only by them keep their
    (scaled) initial UV.

    Args:
        V: vertices [n, 3].
        F: triangles [m, 3], indices into V.
        UV: the starting layout [n, 2]; it must have no flipped non-degenerate triangle (``ValueError``): SLIM's
            line search keeps that invariant, it does not restore it.
        chart: chart id per face [m], charts not sharing vertices; None: the connected components
            (:func:`chart_of_faces`).
        max_iterations: SLIM iterations per chart at most.
        rel_tol: stop a chart when one iteration lowers its energy by less than this fraction.
        tol: the degeneracy threshold of :func:`degenerate_faces`.
        progress: optional wrapper for the chart loop, e.g. ``tqdm.auto.tqdm``.

    Returns:
        A :class:`SlimResult`: ``uv`` [n, 2] (each chart at the scale of its 3D surface, not packed), the
        iterations and the E_d history of each chart in ``np.unique(chart)`` order.
    """

    # imported here, not at the top: libigl is slow to import, and loaded on first use
    import igl

    V, F, UV = check_mesh_uv(V, F, UV)
    if max_iterations < 0:
        raise ValueError(f"max_iterations must be >= 0, got {max_iterations}")
    chart = chart_of_faces(F, len(V)) if chart is None else _check_charts(F, chart)
    keep = ~degenerate_faces(V, F, tol)
    bad = flipped_faces(F, UV) & keep
    if bad.any():
        raise ValueError(f"the initial UV has {int(bad.sum())} flipped triangles; SLIM needs a flip-free start")
    uv = scale_charts_to_area(V, F, UV, chart)
    iterations, energies = [], []
    start = time.perf_counter()
    charts = np.unique(chart)
    for c in progress(charts) if progress else charts:
        faces = F[(chart == c) & keep]
        if len(faces) == 0:
            iterations.append(0)
            energies.append([])
            continue
        verts, local = np.unique(faces, return_inverse=True)
        local = local.reshape(-1, 3)
        Vc, Uc = V[verts], uv[verts]
        energy = _dirichlet_energy(Vc, local, tol)
        history = [energy(Uc)]
        data = igl.slim_precompute(
            np.asfortranarray(Vc),
            np.asfortranarray(local.astype(np.int32)),
            np.asfortranarray(Uc),
            igl.MappingEnergyType.SYMMETRIC_DIRICHLET,
            np.zeros(0, np.int32),
            np.zeros((0, 2)),
            0.0,
        )
        for _ in range(max_iterations):
            Uc = np.array(igl.slim_solve(data, 1))
            history.append(energy(Uc))
            if history[-2] - history[-1] < rel_tol * history[-2]:
                break
        uv[verts] = Uc
        iterations.append(len(history) - 1)
        energies.append(history)
    return SlimResult(uv=uv, iterations=iterations, energy=energies, seconds=time.perf_counter() - start)


def _rotate_to_min_box(uv: np.ndarray) -> np.ndarray:
    """uv rotated (rigidly, about the origin) so its axis-aligned bounding box is smallest, landscape; 1° steps."""
    angles = np.deg2rad(np.arange(0, 90, 1.0))
    c, s = np.cos(angles), np.sin(angles)
    x = uv[:, 0][None] * c[:, None] - uv[:, 1][None] * s[:, None]
    y = uv[:, 0][None] * s[:, None] + uv[:, 1][None] * c[:, None]
    w, h = x.max(1) - x.min(1), y.max(1) - y.min(1)
    k = int(np.argmin(w * h))
    out = np.stack([x[k], y[k]], 1)
    return out if w[k] >= h[k] else np.stack([-out[:, 1], out[:, 0]], 1)  # a further 90°: still a rotation


def pack_charts(UV, F, chart: np.ndarray, padding: float = 0.01, rotate: bool = True) -> tuple[np.ndarray, float]:
    """Shelf-pack the charts' bounding boxes into [0, 1]^2 with ONE common scale (so relative chart sizes, hence
    E_a, are kept): tallest first, left to right in rows; the row width giving the smallest square wins.

    Args:
        UV: UV coordinates [n, 2].
        F: triangles [m, 3], indices into UV.
        chart: chart id per face [m]; charts must not share vertices.
        padding: gap between charts, and margin, as a fraction of the atlas side, in [0, 0.25).
        rotate: first turn each chart to its smallest (landscape) bounding box, a rotation, so no distortion.

    Returns:
        (UV [n, 2] in [0, 1], fraction of the atlas square covered by UV triangles).
    """
    UV = checks.points(UV, "pack_charts: UV", dims=2)
    F = checks.faces(F, len(UV), "pack_charts: F")
    if not 0 <= padding < 0.25:
        raise ValueError(f"padding must be in [0, 0.25), got {padding}")
    chart = _check_charts(F, chart)
    out = UV.copy()
    ids = np.unique(chart)
    verts = [np.unique(F[chart == c]) for c in ids]
    if rotate:
        for v in verts:
            out[v] = _rotate_to_min_box(UV[v])
    lo = np.array([out[v].min(0) for v in verts])
    size = np.array([out[v].max(0) for v in verts]) - lo
    order = np.argsort(-size[:, 1], kind="stable")

    def shelves(width):
        gap = padding * width
        pos = np.zeros_like(lo)
        x = y = row_h = 0.0
        for i in order:
            if x > 0 and x + size[i, 0] > width:
                x, y, row_h = 0.0, y + row_h + gap, 0.0
            pos[i] = (x, y)
            x += size[i, 0] + gap
            row_h = max(row_h, size[i, 1])
        return max((pos + size)[:, 0].max(), y + row_h), pos

    # Try row widths around the side of a square of the same total box area; keep the smallest square.
    side = np.sqrt((size[:, 0] * size[:, 1]).sum())
    widths = np.maximum(side * np.linspace(0.8, 2.0, 49), size[:, 0].max())
    extent, pos = min((shelves(w) for w in widths), key=lambda t: t[0])
    s = (1 - 2 * padding) / extent
    for i, v in enumerate(verts):
        out[v] = padding + s * (out[v] - lo[i] + pos[i])
    used = float(np.abs(signed_uv_area(F, out)).sum())
    return out, used


def xatlas_atlas(V, F, resolution: int = 1024) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """xatlas's own atlas of (V, F) with its default chart options: charts cut by xatlas, parameterised and packed
    in [0, 1]^2.

    Args:
        V: vertices [n, 3].
        F: triangles [m, 3], indices into V.
        resolution: the texture side, in texels, that xatlas packs for.

    Returns:
        (vmapping [n'] int64: the original vertex of each new vertex, F' [m, 3] int64 into the new vertices,
        UV' [n', 2] float64 at one scale for both axes, chart id per face [m]).

    xatlas takes no seed; the same input gives the same atlas (checked in the tests).
    """
    V, F, _ = check_mesh_uv(V, F)
    atlas = xatlas.Atlas()
    atlas.add_mesh(V.astype(np.float32), F.astype(np.uint32))
    pack = xatlas.PackOptions()
    pack.resolution = resolution
    pack.padding = 2
    atlas.generate(xatlas.ChartOptions(), pack)
    if atlas.atlas_count != 1:
        raise RuntimeError(f"xatlas made {atlas.atlas_count} atlases; expected one (raise the resolution)")
    vmapping, indices, uvs = atlas[0]
    indices = indices.astype(np.int64)
    # xatlas divides u by the atlas width and v by its height, which need not be equal (xatlas sizes the atlas to
    # the charts it packed): back to one scale for both axes, so the layout fits a square texture undistorted.
    uv = uvs.astype(np.float64) * np.array([atlas.width, atlas.height]) / max(atlas.width, atlas.height)
    return vmapping.astype(np.int64), indices, uv, chart_of_faces(indices, len(vmapping))


@dataclass
class Parameterization:
    """Everything a before / after view of one mesh needs: the mesh, its charts and three packed UV layouts in
    [0, 1]^2 (AtlasNet's squares as decoded, the same charts scaled to their 3D areas, and after SLIM), each with
    its :class:`Distortion`; plus xatlas's atlas of the same mesh (on xatlas's split vertices)."""

    V: np.ndarray
    F: np.ndarray
    chart: np.ndarray  # per face
    uv: dict = field(default_factory=dict)  # name -> [n, 2] packed UV
    distortion: dict = field(default_factory=dict)  # name -> Distortion
    utilization: dict = field(default_factory=dict)  # name -> fraction of the atlas square covered
    slim: SlimResult | None = None
    xatlas: tuple | None = None  # (vmapping, F', UV', chart per face)

    def charts_of(self, name: str) -> np.ndarray:
        """Chart id per face of layout ``name``: xatlas's own charts for ``"xatlas"``, else the mesh's."""
        return self.xatlas[3] if name == "xatlas" else self.chart

    def table(self) -> list[dict]:
        """One row per layout: E_a, E_s, E_d, flipped / degenerate triangles, charts, mirrored charts, triangles
        folded inside their chart, atlas utilization."""
        rows = []
        for name, d in self.distortion.items():
            chart = self.charts_of(name)
            rows.append(
                {
                    "atlas": name,
                    **d.summary(),
                    "charts": int(len(np.unique(chart))),
                    "mirrored charts": int(len(d.mirrored_charts(chart))),
                    "folded": d.n_folded(chart),
                    "utilization": self.utilization.get(name),
                }
            )
        return rows


def format_layout_table(rows: list[dict]) -> str:
    """:meth:`Parameterization.table` as a text table, one line per layout."""
    lines = [
        f"{'layout':16s} {'E_a':>7s} {'E_s':>7s} {'E_d':>7s} {'charts':>6s} {'flipped':>8s} {'mirrored':>8s} "
        f"{'folded':>6s} {'degen.':>6s} {'UV=0':>5s} {'atlas used':>10s}"
    ]
    for r in rows:
        lines.append(
            f"{r['atlas']:16s} {r['E_a']:7.4f} {r['E_s']:7.4f} {r['E_d']:7.4f} {r['charts']:6d} "
            f"{r['flipped']:8d} {r['mirrored charts']:8d} {r['folded']:6d} {r['degenerate']:6d} "
            f"{r['collapsed']:5d} {r['utilization']:10.1%}"
        )
    return "\n".join(lines)


def parameterize_atlas(
    V,
    F,
    UV,
    chart=None,
    *,
    max_iterations: int = 100,
    rel_tol: float = 1e-5,
    with_xatlas: bool = True,
    padding: float = 0.01,
    progress=None,
) -> Parameterization:
    """The notebook's pipeline for one decoded mesh with per-patch square UVs; returns a :class:`Parameterization`
    with four layouts (``LAYOUT_LABELS`` names them):

    ``atlasnet``   the decoded UVs, every patch a unit square, packed as a grid of equal tiles
    ``atlasnet_scaled``  the same charts, each scaled to its 3D area, then packed
    ``slim``       SLIM per chart from ``atlasnet_scaled``, packed with one common scale
    ``xatlas``     xatlas's own charts and packing of the same mesh (if ``with_xatlas``)

    Args:
        V: the decoded vertices [n, 3] (e.g. ``AtlasMesh.vertices``).
        F: its triangles [m, 3].
        UV: the template coordinate of each vertex [n, 2] (``AtlasMesh.uv`` of a square-patch network).
        chart: chart id per face [m]; None: the connected components (for a grid mesh, the patches).
        max_iterations, rel_tol: SLIM's stopping rule (:func:`slim_charts`).
        with_xatlas: also build and measure xatlas's atlas.
        padding: the packing's gap between charts (:func:`pack_charts`).
        progress: optional wrapper for SLIM's chart loop, e.g. ``tqdm.auto.tqdm``.

    Returns:
        A :class:`Parameterization` holding, per layout, the packed UV, its :class:`Distortion` and the fraction of
        the atlas square it covers.
    """
    V, F, UV = check_mesh_uv(V, F, UV)
    chart = chart_of_faces(F, len(V)) if chart is None else np.asarray(chart)
    result = Parameterization(V=V, F=F, chart=chart)
    scaled = scale_charts_to_area(V, F, UV, chart)
    result.slim = slim_charts(V, F, UV, chart, max_iterations, rel_tol, progress=progress)
    for name, layout in (("atlasnet", UV), ("atlasnet_scaled", scaled), ("slim", result.slim.uv)):
        packed, used = pack_charts(layout, F, chart, padding)
        result.uv[name], result.utilization[name] = packed, used
        result.distortion[name] = distortion(V, F, packed)
    if with_xatlas:
        vm, Fx, UVx, cx = xatlas_atlas(V, F)
        result.xatlas = (vm, Fx, UVx, cx)
        result.distortion["xatlas"] = distortion(V[vm], Fx, UVx)
        result.utilization["xatlas"] = float(np.abs(signed_uv_area(Fx, UVx)).sum())
    return result


def distortion_colors(values, vmax: float = 4.0, cmap: str = "magma_r") -> np.ndarray:
    """RGBA uint8 [m, 4] per value on a log scale from 1 (undistorted, light) to ``vmax`` (dark); NaN grey.

    Args:
        values: distortions >= 1 per face [m], e.g. ``Distortion.stretch`` or ``.area_distortion``; NaN
            (degenerate) is grey, inf is coloured as ``vmax``.
        vmax: the value drawn darkest; larger values are clipped to it.
        cmap: a matplotlib colormap name.

    Returns:
        uint8 array [m, 4], per-face colours for a 3D or UV view.
    """
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    import matplotlib

    values = np.asarray(values, np.float64)
    t = np.clip(np.log(np.where(np.isfinite(values), values, vmax)) / np.log(vmax), 0, 1)
    rgba = matplotlib.colormaps[cmap](t)
    rgba[np.isnan(values)] = (0.6, 0.6, 0.6, 1.0)
    return (rgba * 255).round().astype(np.uint8)


def checker_texture(size: int = 1024, squares: int = 32, colors=((235, 235, 235), (40, 40, 40))):
    """A ``size`` x ``size`` PIL RGB checkerboard with ``squares`` squares per side, one red-tinted diagonal
    line of light squares in 8 so a rotation or mirror of the texture is visible.

    Args:
        size: the image side in pixels, >= 2.
        squares: squares per side, in 1..size.
        colors: the light and the dark squares' RGB, 0..255.
    """
    if size < 2 or squares < 1 or squares > size:
        raise ValueError(f"checker_texture needs size >= 2 and 1 <= squares <= size, got {size}, {squares}")
    i = np.arange(size) * squares // size
    a, b = np.meshgrid(i, i, indexing="ij")
    light = (a + b) % 2 == 0
    img = np.where(light[..., None], np.array(colors[0], np.uint8), np.array(colors[1], np.uint8))
    tint = light & ((a - b) % 16 == 0)
    img[tint] = (235, 120, 100)
    return Image.fromarray(img.astype(np.uint8), "RGB")


def textured_mesh(V, F, UV, image):
    """trimesh.Trimesh with per-vertex UV and ``image`` as base-colour texture (no vertex merging, so UV seams
    between charts stay).

    Args:
        V: vertices [n, 3].
        F: triangles [m, 3].
        UV: texture coordinates [n, 2] in [0, 1] (e.g. a packed layout of :class:`Parameterization`).
        image: the texture, a PIL image (e.g. :func:`checker_texture`).
    """
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    V, F, UV = check_mesh_uv(V, F, UV)
    if UV.min() < 0 or UV.max() > 1:
        raise ValueError(f"UV must lie in [0, 1] for a texture, got range [{UV.min():.3g}, {UV.max():.3g}]")
    material = trimesh.visual.material.SimpleMaterial(image=image)
    visual = trimesh.visual.TextureVisuals(uv=UV, image=image, material=material)
    return trimesh.Trimesh(V, F, visual=visual, process=False)


def save_textured_glb(path: str | os.PathLike, V, F, UV, image, overwrite: bool = True) -> Path:
    """Write a binary glTF with the texture embedded, atomically (temp file + rename); returns its path.

    Args:
        path: the file to write, ending in ``.glb``.
        V, F, UV, image: the mesh, its UV in [0, 1] and its texture, as :func:`textured_mesh` takes them.
        overwrite: False refuses an existing file.
    """
    path = Path(path)
    if path.suffix.lower() != ".glb":
        raise ValueError(f"{path}: expected a .glb file name")
    mesh = textured_mesh(V, F, UV, image)
    return atomic_write(path, lambda tmp: mesh.export(tmp, file_type="glb"), overwrite=overwrite)


def load_textured_glb(path: str | os.PathLike):
    """(V, F, UV, PIL image) of the first textured mesh in a GLB; ValueError when it has no UV or texture."""
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    scene = trimesh.load(path, process=False)
    meshes = list(scene.geometry.values()) if isinstance(scene, trimesh.Scene) else [scene]
    for m in meshes:
        uv = getattr(m.visual, "uv", None)
        mat = getattr(m.visual, "material", None)
        image = getattr(mat, "baseColorTexture", None)
        image = getattr(mat, "image", None) if image is None else image
        if uv is not None and image is not None:
            return np.asarray(m.vertices), np.asarray(m.faces), np.asarray(uv, np.float64), image
    raise ValueError(f"{path}: no mesh with UV coordinates and a texture")
