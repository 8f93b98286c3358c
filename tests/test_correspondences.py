"""Correspondences through the atlas: inverse lookup, transfers, errors, the nearest-neighbour baseline."""

import numpy as np
import pytest
import torch
from helpers import MeshCopies

from atlasnet_lib import correspondences as C
from atlasnet_lib.config import preset
from atlasnet_lib.models import AtlasNet, build_model
from atlasnet_lib.paper import correspondence_benchmark as B


class AnalyticAtlas(AtlasNet):
    """A known atlas: patch k maps uv to a bumpy square at x offset 1.5 k (patches 0.5 apart, so the nearest
    patch is never ambiguous); latent [scale, tx, ty, tz] scales and moves the whole shape. An AtlasNet whose
    ``decode`` is that formula (no PatchDecoder), so ``generate_mesh`` and ``decode_at`` run on it unchanged."""

    def __init__(self, n_patches=3):
        super().__init__(preset("laptop", n_patches=n_patches, latent_dim=4, decoder_widths=(4,)))
        self.decoder = None
        self.eval()

    @staticmethod
    def surface(patch, uv):
        u, v = uv[..., 0], uv[..., 1]
        return torch.stack([u + 1.5 * patch, v, 0.2 * torch.sin(np.pi * u) * torch.sin(np.pi * v)], dim=-1)

    def decode(self, latent, samples):
        patch = torch.arange(samples.shape[1], dtype=samples.dtype).view(1, -1, 1)  # broadcasts over [B, K, P]
        g = self.surface(patch, samples)
        return g * latent[:, 0].view(-1, 1, 1, 1) + latent[:, None, None, 1:]


def _random_atlas_points(model, n, latent, seed=0):
    rng = np.random.default_rng(seed)
    patch = rng.integers(0, model.cfg.n_patches, n)
    uv = rng.uniform(0.02, 0.98, (n, 2)).astype(np.float32)
    return patch, uv, C.decode_at(model, latent, patch, uv)


def _random_model(**overrides):
    torch.manual_seed(0)
    return build_model(preset("laptop", latent_dim=32, decoder_widths=(32, 32), **overrides)).eval()


def test_decode_at_evaluates_each_point_on_its_own_patch():
    model = AnalyticAtlas()
    z = torch.tensor([1.0, 0.0, 0.0, 0.0])
    patch, uv, pts = _random_atlas_points(model, 200, z)
    expected = AnalyticAtlas.surface(torch.from_numpy(patch).float(), torch.from_numpy(uv)).numpy()
    np.testing.assert_allclose(pts, expected, atol=1e-6)


@pytest.mark.parametrize("injection", ["add", "concat"])
def test_decode_at_matches_the_generated_mesh_vertices_in_any_order(injection):
    model = _random_model(n_patches=5, latent_injection=injection)
    z = torch.randn(32)
    mesh = model.generate_mesh(z, 500)
    order = np.random.default_rng(1).permutation(len(mesh.vertices))
    np.testing.assert_allclose(
        C.decode_at(model, z, mesh.patch_ids[order], mesh.uv[order]), mesh.vertices[order], atol=1e-5
    )


def test_nearest_atlas_coordinates_recover_known_patch_and_uv_on_an_analytic_atlas():
    model = AnalyticAtlas()
    z = torch.tensor([1.0, 0.0, 0.0, 0.0])
    patch, uv, pts = _random_atlas_points(model, 500, z)
    mesh = model.generate_mesh(z, 3 * 60 * 60)
    found_patch, found_uv, sq = C.nearest_atlas_coordinates(mesh, pts)
    assert (found_patch == patch).all()
    assert np.abs(found_uv - uv).max() < 2e-3  # a 60 x 60 grid: spacing 0.017, linear interpolation inside it
    assert np.sqrt(sq).max() < 1e-3


def test_transfer_points_follows_a_known_change_of_latent():
    model = AnalyticAtlas()
    za, zb = torch.tensor([1.0, 0.0, 0.0, 0.0]), torch.tensor([2.0, 0.5, -1.0, 3.0])
    _, _, pts = _random_atlas_points(model, 300, za, seed=2)
    moved = C.transfer_points(model, za, zb, pts, n_points=3 * 60 * 60)
    np.testing.assert_allclose(moved, 2.0 * pts + np.array([0.5, -1.0, 3.0]), atol=5e-3)


@pytest.mark.parametrize("template", ["square", "sphere"])
def test_transfer_between_identical_latents_returns_the_atlas_points(template):
    model = _random_model(template=template, n_patches=25 if template == "square" else 1)
    z = torch.randn(32)
    mesh = model.generate_mesh(z, 1000)
    np.testing.assert_allclose(C.transfer_points(model, z, z, mesh.vertices, mesh_a=mesh), mesh.vertices, atol=1e-4)


def test_sphere_coordinates_stay_on_the_unit_sphere():
    model = _random_model(template="sphere", n_patches=1)
    mesh = model.generate_mesh(torch.randn(32), 500)
    query = mesh.vertices[:100] + 0.01 * np.random.default_rng(0).normal(size=(100, 3))
    _, coords, _ = C.nearest_atlas_coordinates(mesh, query)
    np.testing.assert_allclose(np.linalg.norm(coords, axis=1), 1.0, atol=1e-5)


def test_interpolation_starts_and_ends_at_the_two_latents():
    za, zb = torch.randn(8), torch.randn(8)
    z = C.interpolate_latents(za, zb, 5)
    assert z.shape == (5, 8)
    torch.testing.assert_close(z[0], za)
    torch.testing.assert_close(z[-1], zb)
    torch.testing.assert_close(z[2], (za + zb) / 2)


def test_interpolation_meshes_share_one_template_grid():
    model = _random_model(n_patches=5)
    meshes = C.interpolation_meshes(model, torch.randn(32), torch.randn(32), weights=3, n_points=500)
    assert len(meshes) == 3
    for m in meshes[1:]:
        assert (m.faces == meshes[0].faces).all() and (m.patch_ids == meshes[0].patch_ids).all()
    assert not np.allclose(meshes[0].vertices, meshes[-1].vertices)


def test_transferred_colours_are_the_reference_colours_at_the_same_template_points():
    model = _random_model(n_patches=4)
    ref, colors, others = C.transfer_colors(model, torch.randn(32), torch.randn(2, 32), n_points=400)
    assert colors.shape == (len(ref.vertices), 3) and colors.min() >= 0 and colors.max() <= 1
    np.testing.assert_allclose(colors, C.position_colors(ref.vertices))
    assert all((o.uv == ref.uv).all() and (o.patch_ids == ref.patch_ids).all() for o in others)
    images = C.patch_images(ref, ref.uv)  # each pixel holds its own (u, v): row = v, column = u
    rows, cols = images.shape[1:3]
    assert images.shape[0] == 4
    np.testing.assert_allclose(images[2, :, -1, 0], 1.0)
    np.testing.assert_allclose(images[2, 0, :, 1], 0.0)
    np.testing.assert_allclose(images[1, rows - 1, cols // 2], [(cols // 2) / (cols - 1), 1.0], atol=1e-6)


def test_correspondence_errors_of_a_known_offset():
    truth = np.random.default_rng(0).normal(size=(1000, 3))
    e = C.correspondence_errors(truth + np.array([0.0, 0.3, 0.4]), truth)
    np.testing.assert_allclose(e, 0.5, atol=1e-12)
    np.testing.assert_allclose(C.fraction_within(e, [0.49, 0.51, 1.0]), [0.0, 1.0, 1.0])
    two_pairs = np.stack([e, 2 * e])
    s = C.error_summary(two_pairs)
    assert s["mean"] == pytest.approx(0.75) and s["pair_best"] == pytest.approx(0.5)
    assert s["pair_worst"] == pytest.approx(1.0) and s["n_pairs"] == 2 and s["n_vertices"] == 1000


def test_area_weighted_summaries_count_surface_not_vertices():
    # Two triangles of areas 0.5 and 4.5 sharing no vertex: errors 1 on the small one, 0 on the big one.
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [3, 0, 1], [0, 3, 1]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    w = C.vertex_areas(V, F)
    np.testing.assert_allclose(w, [0.5 / 3] * 3 + [1.5] * 3)
    e = np.array([[1.0, 1, 1, 0, 0, 0]])
    s = C.error_summary(e, np.array([w]))
    assert s["mean"] == pytest.approx(0.5) and s["weighted_mean"] == pytest.approx(0.1)
    np.testing.assert_allclose(C.fraction_within(e, [0.5, 1.0], np.array([w])), [0.9, 1.0])
    with pytest.raises(ValueError, match="weights must have the errors' shape"):
        C.error_summary(e, w[:3])
    with pytest.raises(ValueError, match=r"F indexes vertices outside \[0, 6\)"):
        C.vertex_areas(V, np.array([[0, 1, 9]]))


def _lumpy_body(n=3000, seed=0):
    """An asymmetric cloud (three axes of different length, an off-centre bump): no self-similar rotation."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = 1.0 + 0.3 * np.exp(-8 * ((d - np.array([0.6, 0.6, 0.5])) ** 2).sum(1))
    return d * r[:, None] * np.array([1.0, 0.6, 0.35])


def test_nearest_neighbour_baseline_on_a_rigidly_moved_copy_is_exact():
    A = _lumpy_body()
    angle = np.deg2rad(12)
    R = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    B = A @ R.T + np.array([0.1, -0.05, 0.08])
    index, M = C.nearest_neighbour_correspondences(A, B, "similarity", n_icp_points=3000)
    assert C.correspondence_errors(B[index], B).max() < 1e-6
    np.testing.assert_allclose(M[:3, :3], R, atol=1e-6)
    index, _ = C.nearest_neighbour_correspondences(A, B, "none")
    assert C.correspondence_errors(B[index], B).mean() > 0.01  # without the alignment the copy is mismatched


def test_correspondence_benchmark_reports_every_method_per_pair_and_vertex():
    data = MeshCopies()
    pairs = [(0, 1), (2, 0)]
    r = B.correspondence_benchmark(
        data, pairs, {"random": _random_model(n_patches=4)}, n_atlas_points=400, progress=False
    )
    assert set(r["errors"]) == {"random", "random + snap", "NN, no alignment", "NN after ICP"}
    assert all(e.shape == (2, len(data.V[0])) for e in r["errors"].values())
    np.testing.assert_allclose(r["scale"], 0.8)
    assert r["errors"]["NN after ICP"].max() < 1e-4  # translated copies: ICP undoes the shift exactly
    np.testing.assert_allclose(
        r["area_weights"].sum(1), [C.vertex_areas(*data.ground_truth_mesh(b)).sum() for _, b in pairs], rtol=1e-5
    )
    assert r["bodies"] == [0, 1, 2] and r["surface_distance"]["random"].shape == (3, len(data.V[0]))
    again = B.correspondence_benchmark(
        data, pairs, {"random": _random_model(n_patches=4)}, n_atlas_points=400, progress=False
    )
    assert all((again["errors"][k] == v).all() for k, v in r["errors"].items())  # deterministic


def test_correspondence_benchmark_refines_the_named_models_atlases_to_each_body():
    from atlasnet_lib.refine import RefineConfig

    data = MeshCopies()
    pairs = [(0, 1), (2, 0)]
    model = _random_model(n_patches=4)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    r = B.correspondence_benchmark(
        data,
        pairs,
        {"ff": model, "refined": model},
        n_atlas_points=400,
        progress=False,
        refinements={"refined": RefineConfig(steps=15, what="latent+decoder", n_points=400)},
    )
    # the refined atlases lie closer to each body's true vertices than the feed-forward ones
    assert r["surface_distance"]["refined"].mean() < r["surface_distance"]["ff"].mean()
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())
    with pytest.raises(ValueError, match="refinements for models not given"):
        B.correspondence_benchmark(data, pairs, {"ff": model}, progress=False, refinements={"x": RefineConfig()})


def test_bad_inputs_raise_clear_errors():
    model = _random_model(n_patches=4)
    z = torch.randn(32)
    with pytest.raises(ValueError, match="same shape"):
        C.correspondence_errors(np.zeros((10, 3)), np.zeros((9, 3)))
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        C.correspondence_errors(np.zeros((10, 2)), np.zeros((10, 2)))
    with pytest.raises(ValueError, match="NaN"):
        C.nearest_atlas_coordinates(model.generate_mesh(z, 100), np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match=r"coords must be \[N, 2\]"):
        C.decode_at(model, z, np.zeros(5, int), np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"patch_ids must be integers in \[0, 4\)"):
        C.decode_at(model, z, np.full(5, 4), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="latent_dim=32"):
        model.generate_mesh(torch.randn(16), 100)
    with pytest.raises(ValueError, match="one latent code"):
        model.generate_mesh(torch.randn(2, 32), 100)
    with pytest.raises(ValueError, match="differ in size"):
        C.interpolate_latents(torch.randn(8), torch.randn(9))
    with pytest.raises(ValueError, match="n_pairs"):
        C.random_pairs(3, 7)
    with pytest.raises(ValueError, match="align"):
        C.nearest_neighbour_correspondences(np.zeros((5, 3)), np.zeros((5, 3)), "affine")
    with pytest.raises(ValueError, match="patch_images needs square"):
        sphere = _random_model(template="sphere", n_patches=1)
        C.patch_images(sphere.generate_mesh(z, 100), np.zeros((100, 3)))
    model.train()
    with pytest.raises(ValueError, match="training mode"):
        C.shape_latents(model, torch.zeros(2, 100, 3))


def test_random_pairs_are_distinct_ordered_pairs_of_different_shapes_and_seeded():
    pairs = C.random_pairs(5, 20, seed=3)
    assert len(set(pairs)) == 20 and all(a != b for a, b in pairs)
    assert all(0 <= a < 5 and 0 <= b < 5 for a, b in pairs)
    assert C.random_pairs(5, 8, seed=3) == C.random_pairs(5, 8, seed=3)
    assert C.random_pairs(50, 8, seed=3) != C.random_pairs(50, 8, seed=4)


def test_pulled_colours_follow_exact_correspondences_and_colour_every_vertex_of_b():
    rng = np.random.default_rng(0)
    V_b = rng.normal(size=(50, 3))
    perm = rng.permutation(50)
    colors_a = rng.uniform(size=(50, 3))
    # A's point i lands exactly on B's vertex perm[i]: that vertex takes colour i
    pulled = C.pull_colors(colors_a, V_b[perm], V_b)
    np.testing.assert_array_equal(pulled[perm], colors_a)
    # two predictions only: every vertex of B still gets a colour, that of the prediction nearest to it
    piled = C.pull_colors(colors_a[:2], np.array([[-1.0, 0, 0], [1.0, 0, 0]]), V_b)
    assert piled.shape == (50, 3) and (piled == colors_a[np.where(V_b[:, 0] > 0, 1, 0)]).all()
    with pytest.raises(ValueError, match="colors_a has 3 rows for 50 predicted points"):
        C.pull_colors(colors_a[:3], V_b, V_b)
