"""Distortion measures, SLIM per chart, packing, the textured GLB and the test-set study of
``atlasnet_lib.parameterization``."""

import numpy as np
import pytest
import torch

from atlasnet_lib import parameterization as P
from atlasnet_lib.config import preset
from atlasnet_lib.models import AtlasNet
from atlasnet_lib.paper import distortion_study as D
from atlasnet_lib.templates import square_grid


def _rotation(seed=0):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _flat_grid(rows=6, seed=0):
    """A regular grid lying in a randomly rotated plane of 3D, with its planar coordinates as UV."""
    UV, F = square_grid(rows)
    UV = UV.astype(np.float64)
    V = np.c_[UV, np.zeros(len(UV))] @ _rotation(seed).T + [0.3, -1.0, 2.0]
    return V, F, UV


def _bent_patch(rows=9):
    """The unit square bent onto a quarter cylinder and stretched along one axis: UV = grid is far from isometric."""
    UV, F = square_grid(rows)
    UV = UV.astype(np.float64)
    angle = UV[:, 0] * np.pi / 2
    V = np.c_[np.cos(angle), np.sin(angle), 3.0 * UV[:, 1] ** 2]
    return V, F, UV


def test_identity_map_has_unit_singular_values_and_energies():
    V, F, UV = _flat_grid()
    d = P.distortion(V, F, UV)
    assert np.allclose(d.sigma, 1.0, atol=1e-12)
    assert d.E_a == pytest.approx(1.0, abs=1e-12)
    assert d.E_s == pytest.approx(1.0, abs=1e-12)
    assert d.E_d == pytest.approx(1.0, abs=1e-12)
    assert d.n_flipped == 0 and d.n_degenerate == 0 and d.n_collapsed == 0
    J = P.triangle_jacobians(V, F, UV)
    # Each triangle's frame is its own, so J is a rotation: orthogonal with det +1.
    assert np.allclose(np.einsum("mji,mjk->mik", J, J), np.eye(2), atol=1e-12)
    assert np.allclose(np.linalg.det(J), 1.0)


def test_pure_scale_is_undone_by_the_area_normalisation():
    V, F, UV = _flat_grid()
    J = P.triangle_jacobians(V, F, 3.0 * UV)
    assert np.allclose(np.linalg.svd(J, compute_uv=False), 3.0)
    d = P.distortion(V, F, 3.0 * UV)
    assert d.uv_scale == pytest.approx(1 / 3)
    assert np.allclose(d.sigma, 1.0) and d.E_a == pytest.approx(1.0) and d.E_s == pytest.approx(1.0)


@pytest.mark.parametrize(
    "A, s1, s2",
    [
        (np.array([[2.0, 0.0], [0.0, 0.5]]), 2.0, 0.5),  # area-preserving stretch
        (np.array([[1.0, 1.0], [0.0, 1.0]]), (1 + 5**0.5) / 2, (5**0.5 - 1) / 2),  # shear: golden ratio
    ],
)
def test_linear_map_has_its_known_singular_values(A, s1, s2):
    V, F, UV = _flat_grid(seed=1)
    d = P.distortion(V, F, UV @ A.T)
    assert abs(np.linalg.det(A)) == pytest.approx(1.0)  # so the normalisation leaves them alone
    assert np.allclose(d.sigma[:, 0], s1) and np.allclose(d.sigma[:, 1], s2)
    assert d.E_a == pytest.approx(1.0)
    assert d.E_s == pytest.approx(s1 / s2)
    assert d.E_d == pytest.approx((s1**2 + s2**2 + s1**-2 + s2**-2) / 4)


def test_area_distortion_is_normalised_globally_and_area_weighted():
    # Two separate unit right triangles; the first is drawn 2x larger in UV (4x its area).
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 1, 0]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    UV = np.array([[0, 0], [2, 0], [0, 2], [5, 0], [6, 0], [5, 1]], float)
    d = P.distortion(V, F, UV)
    # Total UV area 2.5 vs 3D area 1: scale c^2 = 0.4, area ratios 1.6 and 0.4 -> e_a 1.6 and 2.5, equal weights.
    assert d.uv_scale**2 == pytest.approx(0.4)
    assert np.allclose(d.area_distortion, [1.6, 2.5])
    assert d.E_a == pytest.approx(2.05)
    assert d.E_s == pytest.approx(1.0)


def test_flipped_triangle_is_detected_and_a_mirrored_chart_is_told_apart():
    V, F, UV = _flat_grid()
    assert not P.flipped_faces(F, UV).any()
    mirrored = UV * [-1.0, 1.0]
    assert P.flipped_faces(F, mirrored).all()
    d = P.distortion(V, F, mirrored)
    chart = np.zeros(len(F), int)
    assert list(d.mirrored_charts(chart)) == [0] and d.n_folded(chart) == 0
    # Fold one interior vertex over its neighbours: some triangles flip inside a chart that keeps its orientation.
    folded = UV.copy()
    inner = 2 * 6 + 2
    folded[inner] = UV[inner] + [0.45, 0.0]
    flips = P.flipped_faces(F, folded)
    assert 0 < flips.sum() < 6
    d = P.distortion(V, F, folded)
    assert d.n_flipped == flips.sum() and d.n_folded(chart) == flips.sum()
    assert len(d.mirrored_charts(chart)) == 0


def test_degenerate_3d_triangle_is_counted_and_excluded():
    V, F, UV = _flat_grid(rows=4)
    V = V.copy()
    V[5] = V[4]  # zero-length edge: the triangles using both vertices collapse
    degenerate = P.degenerate_faces(V, F)
    assert degenerate.sum() == int(((F == 4).any(1) & (F == 5).any(1)).sum()) >= 1
    d = P.distortion(V, F, UV)
    assert d.n_degenerate == degenerate.sum()
    assert np.isnan(d.sigma[degenerate]).all() and np.isfinite(d.sigma[~degenerate]).all()
    assert np.isfinite([d.E_a, d.E_s, d.E_d]).all()


def test_degenerate_means_thinner_than_the_tolerance():
    F = np.array([[0, 1, 2]])
    for height, expected in [(1e-9, True), (1e-4, False)]:
        V = np.array([[0, 0, 0], [1, 0, 0], [0.5, height, 0]])
        assert P.degenerate_faces(V, F)[0] == expected


def test_zero_area_uv_triangle_is_counted_as_collapsed_not_averaged():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 1, 0]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    UV = np.array([[0, 0], [1, 0], [0, 1], [5, 0], [6, 0], [7, 0]], float)  # second one: a segment in UV
    d = P.distortion(V, F, UV)
    assert d.n_collapsed == 1 and list(d.collapsed) == [False, True] and d.flipped[1]
    # The normalisation still counts all 3D area (1) against the UV area (0.5): the first triangle has e_a = 2.
    assert d.E_a == pytest.approx(2.0) and d.E_s == pytest.approx(1.0)


def test_slim_lowers_the_energy_without_flips_and_is_deterministic():
    V, F, UV = _bent_patch()
    before = P.distortion(V, F, UV)
    result = P.slim_charts(V, F, UV, max_iterations=50)
    after = P.distortion(V, F, result.uv)
    assert after.E_d < before.E_d - 0.1
    assert after.E_s < before.E_s and after.E_a < before.E_a
    assert after.E_s < 1.1 and after.E_a < 1.1
    assert not P.flipped_faces(F, result.uv).any()
    assert result.energy[0][-1] < result.energy[0][0]
    assert np.array_equal(P.slim_charts(V, F, UV, max_iterations=50).uv, result.uv)


def test_slim_runs_each_chart_and_skips_degenerate_triangles():
    V1, F1, UV1 = _bent_patch(6)
    V2, F2, UV2 = _bent_patch(6)
    V2 = V2.copy()
    V2[8] = V2[7]  # zero-length edge: degenerate triangles in the second chart
    V = np.r_[V1, V2 + [4.0, 0, 0]]
    F = np.r_[F1, F2 + len(V1)]
    UV = np.r_[UV1, UV2]
    chart = P.chart_of_faces(F)
    assert sorted(set(chart)) == [0, 1]
    result = P.slim_charts(V, F, UV, chart, max_iterations=30)
    assert len(result.iterations) == 2 and min(result.iterations) >= 1
    assert np.isfinite(result.uv).all()
    keep = ~P.degenerate_faces(V, F)
    assert (~keep).sum() >= 1
    assert not (P.flipped_faces(F, result.uv) & keep).any()


def test_slim_refuses_a_start_with_flips():
    V, F, UV = _bent_patch()
    with pytest.raises(ValueError, match="flipped"):
        P.slim_charts(V, F, UV * [-1.0, 1.0])


def test_packing_keeps_distortion_and_fits_the_unit_square():
    V, F, UV = _bent_patch(6)
    V = np.r_[V, 2 * V + 5]
    F = np.r_[F, F + len(UV)]
    UV = np.r_[UV, UV * [3.0, 1.0]]
    chart = P.chart_of_faces(F)
    packed, used = P.pack_charts(UV, F, chart)
    assert packed.min() >= 0 and packed.max() <= 1 and 0 < used < 1
    scaled = P.scale_charts_to_area(V, F, UV, chart)
    packed_scaled, _ = P.pack_charts(scaled, F, chart)
    # A rotation per chart and one common scale: per-chart singular values unchanged after normalisation.
    a, b = P.distortion(V, F, scaled), P.distortion(V, F, packed_scaled)
    assert np.allclose(a.sigma, b.sigma, rtol=1e-9)
    assert not P.flipped_faces(F, packed_scaled).any()


def test_charts_sharing_vertices_are_rejected():
    V, F, UV = _flat_grid(rows=3)
    chart = np.arange(len(F)) % 2
    with pytest.raises(ValueError, match="share vertices"):
        P.scale_charts_to_area(V, F, UV, chart)


def test_xatlas_atlas_is_flip_free_up_to_mirrors_and_deterministic():
    V, F, _ = _bent_patch(8)
    vm, Fx, UVx, chart = P.xatlas_atlas(V, F, resolution=256)
    assert Fx.shape == F.shape and UVx.min() >= 0 and UVx.max() <= 1
    assert np.allclose(V[vm][Fx], V[F])  # same triangles, split vertices
    d = P.distortion(V[vm], Fx, UVx)
    assert d.n_folded(chart) == 0 and d.E_s < 1.1 and d.E_a < 1.1
    again = P.xatlas_atlas(V, F, resolution=256)
    assert np.array_equal(again[2], UVx)


def test_glb_round_trip_keeps_uv_in_unit_square_and_texture(tmp_path):
    V, F, UV = _bent_patch(5)
    texture = P.checker_texture(64, 8)
    path = P.save_textured_glb(tmp_path / "patch.glb", V, F, UV, texture)
    assert path.is_file() and not list(tmp_path.glob(".patch.*"))
    V2, F2, UV2, image = P.load_textured_glb(path)
    assert np.allclose(V2, V, atol=1e-6) and np.array_equal(F2, F)
    assert UV2.shape == UV.shape and UV2.min() >= 0 and UV2.max() <= 1
    assert np.allclose(UV2, UV, atol=1e-6)
    assert image.size == (64, 64)
    assert np.array_equal(np.asarray(image.convert("RGB")), np.asarray(texture))


def test_checker_texture_alternates_and_rejects_bad_sizes():
    tex = np.asarray(P.checker_texture(16, 4))
    assert tex.shape == (16, 16, 3)
    assert not np.array_equal(tex[0, 0], tex[0, 4]) and np.array_equal(tex[0, 0], tex[4, 4])
    with pytest.raises(ValueError, match="squares"):
        P.checker_texture(16, 32)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda V, F, UV: (V[:, :2], F, UV), r"V must be \[N, 3\], got \[9, 2\]"),
        (lambda V, F, UV: (V, F[:, :2], UV), r"F must be .*\[m, 3\]"),
        (lambda V, F, UV: (V, F.astype(float), UV), "integer"),
        (lambda V, F, UV: (V, F + 1, UV), "indexes vertices"),
        (lambda V, F, UV: (V, F, UV[:-1]), "one row per vertex"),
        (lambda V, F, UV: (np.where(np.arange(len(V))[:, None] == 3, np.nan, V), F, UV), "V has 1 of"),
        (lambda V, F, UV: (V, F, np.where(np.arange(len(UV))[:, None] == 0, np.inf, UV)), "UV has 1 of"),
    ],
)
def test_bad_input_gives_one_clear_error(change, message):
    V, F, UV = change(*_flat_grid(rows=3))
    with pytest.raises(ValueError, match=message):
        P.distortion(V, F, UV)


def test_uv_outside_the_unit_square_cannot_be_textured(tmp_path):
    V, F, UV = _flat_grid(rows=3)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        P.save_textured_glb(tmp_path / "x.glb", V, F, UV * 2, P.checker_texture(16, 4))
    with pytest.raises(ValueError, match=".glb"):
        P.save_textured_glb(tmp_path / "x.obj", V, F, UV, P.checker_texture(16, 4))


def test_chart_outlines_are_the_edges_of_one_triangle_only():
    UV, F = square_grid(4)  # 4 x 4 vertices, 18 triangles: the boundary is 12 unit-grid edges
    segments = P.chart_outlines(UV, F)
    assert segments.shape == (12, 2, 2)
    on_border = np.isclose(segments, 0) | np.isclose(segments, 1)
    # each boundary segment lies on one side of the unit square: both ends share a coordinate that is 0 or 1
    assert all(
        (on_border[k, 0] & on_border[k, 1] & np.isclose(segments[k, 0], segments[k, 1])).any()
        for k in range(len(segments))
    )
    # two charts side by side (no shared vertices): twice the outline
    two = P.chart_outlines(np.r_[UV, UV + [2.0, 0.0]], np.r_[F, F + len(UV)])
    assert len(two) == 24
    with pytest.raises(ValueError, match="chart_outlines: F"):
        P.chart_outlines(UV, F + len(UV))


def test_layout_table_has_a_header_and_one_aligned_line_per_layout():
    V, F, UV = _bent_patch(6)
    rows = P.parameterize_atlas(V, F, UV, max_iterations=5).table()
    lines = P.format_layout_table(rows).splitlines()
    assert lines[0].split() == [
        "layout",
        "E_a",
        "E_s",
        "E_d",
        "charts",
        "flipped",
        "mirrored",
        "folded",
        "degen.",
        "UV=0",
        "atlas",
        "used",
    ]
    assert [line.split()[0] for line in lines[1:]] == [r["atlas"] for r in rows]
    assert len({len(line) for line in lines}) == 1  # fixed-width columns
    slim = lines[1 + [r["atlas"] for r in rows].index("slim")].split()
    assert float(slim[1]) == pytest.approx(rows[2]["E_a"], abs=1e-4) and slim[-1] == f"{rows[2]['utilization']:.1%}"


class _Records:
    """A dataset stand-in: ``records[i].category / .name`` and ``[i]["points"]``, as ShapeNetDataset gives."""

    def __init__(self, categories):
        from types import SimpleNamespace

        self.records = [SimpleNamespace(category=c, name=f"{c}_{i}") for i, c in enumerate(categories)]
        self.points = torch.rand(len(categories), 300, 3, generator=torch.Generator().manual_seed(0)) - 0.5

    def __len__(self):
        return len(self.records)

    def __getitem__(self, i):
        return {"points": self.points[i]}


class _FlatRectangles(AtlasNet):
    """Whatever the shape, patch k decodes uv to the flat rectangle (2u + 3k, v, 0): the decoded UVs stretch every
    triangle by exactly 2 in one direction and keep areas equal, and an isometric flattening exists."""

    def __init__(self, n_patches=2):
        super().__init__(preset("laptop", n_patches=n_patches, latent_dim=8, decoder_widths=(8,)))
        self.decoder = None
        self.eval()

    def decode(self, latent, samples):
        patch = torch.arange(samples.shape[1], dtype=samples.dtype).view(1, -1, 1)  # [1, K, P] with samples
        u, v = samples[..., 0], samples[..., 1]
        rect = torch.stack([2 * u + 3.0 * patch, v, torch.zeros_like(u)], dim=-1)
        return rect.expand(latent.shape[0], *rect.shape[1:])


def test_distortion_study_measures_the_decoded_atlas_and_slim_removes_a_known_stretch():
    data = _Records(["car", "chair", "car"])
    seen = []
    rows = D.distortion_study(
        _FlatRectangles(),
        data,
        resolution=6,
        max_iterations=50,
        shapes=[0, 2],
        progress=lambda shapes: seen.append(list(shapes)) or shapes,
    )
    assert seen == [[0, 2]] and [r["name"] for r in rows] == ["car_0", "car_2"]
    for r in rows:
        assert r["atlasnet_E_s"] == pytest.approx(2.0) and r["atlasnet_E_a"] == pytest.approx(1.0)
        assert r["atlasnet_scaled_E_s"] == pytest.approx(2.0)  # a scale per chart cannot undo a stretch
        assert r["slim_E_s"] < 1.01 and r["slim_E_a"] < 1.01
        assert r["xatlas_E_s"] < 1.01 and r["xatlas_folded"] == 0
        assert r["atlasnet_charts"] == 2 and r["degenerate"] == 0
        assert 0 < r["slim_utilization"] <= 1 and 0 < r["xatlas_utilization"] <= 1
    with pytest.raises(ValueError, match="square patches"):
        D.distortion_study(_random_sphere_model(), data, resolution=6)


def _random_sphere_model():
    torch.manual_seed(0)
    return AtlasNet(preset("laptop", template="sphere", n_patches=1, latent_dim=8, decoder_widths=(8,))).eval()


def _study_row(category, name, e_a, e_s, xatlas_charts=50, mirrored=25):
    return {
        "category": category,
        "name": name,
        "degenerate": 1,
        "atlasnet_charts": 25,
        "xatlas_charts": xatlas_charts,
        "xatlas_mirrored": mirrored,
        "xatlas_folded": 2,
        "slim_utilization": 0.5,
        "xatlas_utilization": 0.6,
        "slim_seconds": 1.0,
        **{
            f"{layout}_{m}": {"E_a": e_a, "E_s": e_s}[m] + k
            for k, layout in enumerate(P.LAYOUT_LABELS)
            for m in ("E_a", "E_s")
        },
    }


def test_distortion_study_text_gives_the_paper_the_means_and_each_category():
    rows = [
        _study_row("car", "a", 2.0, 3.0),
        _study_row("car", "b", 3.0, 5.0, 100, 25),
        _study_row("bench", "c", 1.0, 1.0),
    ]
    text = D.format_distortion_study(rows, paper={"inferred atlas": (1.9004, 6.1613)})
    lines = text.splitlines()
    assert lines[0].startswith("3 shapes, 3 degenerate 3D triangles in total") and lines[0].endswith("chart: 6")
    assert " s per shape" not in text  # seconds measure the machine, not the atlas
    assert "xatlas: 67 charts per shape on average (min 50, max 100), 42% of them mirrored; AtlasNet: 25." in lines[1]
    by_label = {line[:24].strip(): line[24:].split() for line in lines if line[:24].strip()}
    assert by_label["paper, inferred atlas"] == ["1.9004", "6.1613"]
    # layout k adds k to every value of _study_row: the mean of (2, 3, 1) + k and of (3, 5, 1) + k
    for k, label in enumerate(P.LAYOUT_LABELS.values()):
        assert by_label[label] == [f"{2 + k:.4f}", f"{3 + k:.4f}"]
    first = lines.index("per category (mean over its shapes):") + 2
    cats = {line.split()[0]: line.split()[1:] for line in lines[first:]}
    assert list(cats) == ["bench", "car"]
    # n, then the means of AtlasNet's E_a and E_s, SLIM's E_a and E_s, xatlas's E_s
    assert cats["car"] == ["2", "2.5000", "4.0000", "4.5000", "6.0000", "7.0000"]
    default = D.format_distortion_study(rows)  # the paper's two rows of section 5.3
    assert "paper, optimised" in default and "1.0016" in default
    with pytest.raises(ValueError, match="no rows"):
        D.format_distortion_study([])
