"""Evaluation criteria (paper section 5, Tables 1-2): Chamfer x10^3, F-score, Metro, similarity ICP, oracles."""

import numpy as np
import pytest
import torch
import trimesh

from atlasnet_lib.losses import chamfer_distance, fscore
from atlasnet_lib.metrics import chamfer_x1e3, fscore_at, icp_similarity, log_area_ratio, metro_distance, oracle_psr


def _sphere(radius=1.0, center=(0.0, 0.0, 0.0), subdivisions=4):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(s.vertices) + np.asarray(center), np.asarray(s.faces)


def _square(half):
    """Two-triangle square [-half, half]^2 at z = 0."""
    V = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], dtype=np.float64)
    return V, np.array([[0, 1, 2], [0, 2, 3]])


def test_metro_of_a_mesh_with_itself_is_zero():
    V, F = _sphere()
    r = metro_distance(V, F, V, F, n_samples=20_000, seed=0)
    assert r.mean < 1e-6 and r.max < 1e-5


def test_metro_between_concentric_spheres_of_radius_1_and_1p1_is_0p1_mean_and_max():
    V1, F1 = _sphere(1.0)
    V2, F2 = _sphere(1.1)
    r = metro_distance(V1, F1, V2, F2, n_samples=50_000, seed=0)
    # The icosphere chords sit up to 0.0013 inside their sphere, hence the tolerance.
    assert abs(r.mean - 0.1) < 0.002 and abs(r.max - 0.1) < 0.002
    assert abs(r.mean_12 - 0.1) < 0.002 and abs(r.mean_21 - 0.1) < 0.002


def test_metro_samples_faces_not_only_vertices():
    # An icosahedron's 12 vertices lie on the unit sphere, its faces do not: vertex-only sampling would report ~0.
    Vc, Fc = _sphere(subdivisions=0)
    Vf, Ff = _sphere(subdivisions=5)
    r = metro_distance(Vc, Fc, Vf, Ff, n_samples=50_000, seed=0)
    samples, _ = trimesh.sample.sample_surface(trimesh.Trimesh(Vc, Fc), 200_000, seed=1)
    expected = np.mean(1.0 - np.linalg.norm(samples, axis=1))  # distance to the (near-exact) sphere
    assert expected > 0.1
    assert abs(r.mean_12 - expected) < 0.003


def test_metro_keeps_samples_farther_than_half_the_bounding_box_diagonal():
    # Unit spheres 10 apart: every distance (8 to 10) exceeds pymeshlab's default cut-off, 50% of the sampled mesh's
    # bounding-box diagonal (1.73), which drops all samples and reports mean NaN, max 0 (measured).
    # For p uniform on the unit sphere and |c| = 10, E|p - c| = 10 + 1/30, so the mean distance is 9 + 1/30.
    V1, F1 = _sphere()
    V2, F2 = _sphere(center=(10.0, 0.0, 0.0))
    r = metro_distance(V1, F1, V2, F2, n_samples=20_000, seed=0)
    assert abs(r.mean - (9.0 + 1 / 30)) < 0.01
    assert abs(r.max - 10.0) < 0.01


def test_metro_is_symmetric_in_its_two_meshes():
    V1, F1 = _sphere(0.8)
    box = trimesh.creation.box(extents=(1.0, 2.0, 1.4))
    V2, F2 = np.asarray(box.vertices), np.asarray(box.faces)
    ab = metro_distance(V1, F1, V2, F2, n_samples=50_000, seed=0)
    ba = metro_distance(V2, F2, V1, F1, n_samples=50_000, seed=0)
    assert abs(ab.mean - ba.mean) < 0.01 * ab.mean
    assert abs(ab.mean_12 - ba.mean_21) < 0.01 * ab.mean_12 and abs(ab.mean_21 - ba.mean_12) < 0.01 * ab.mean_21
    assert abs(ab.max - ba.max) < 0.02 * ab.max


def test_metro_mean_averages_the_two_directional_means_and_max_takes_the_larger():
    # A small square inside a big one, same plane: small -> big is 0 everywhere, big -> small is not.
    Vs, Fs = _square(0.5)
    Vb, Fb = _square(1.0)
    r = metro_distance(Vs, Fs, Vb, Fb, n_samples=50_000, seed=0)
    q = np.random.default_rng(0).uniform(-1, 1, size=(400_000, 2))
    expected_21 = np.linalg.norm(np.clip(np.abs(q) - 0.5, 0, None), axis=1).mean()  # distance to the small square
    assert r.mean_12 < 1e-6 and r.max_12 < 1e-6
    assert abs(r.mean_21 - expected_21) < 0.005
    assert r.mean == pytest.approx(0.5 * (r.mean_12 + r.mean_21))
    assert r.max == r.max_21 and abs(r.max - np.sqrt(0.5)) < 0.01  # corner (1, 1) to (0.5, 0.5)


def test_metro_is_reproducible_for_a_seed():
    V1, F1 = _sphere(1.0, subdivisions=2)
    V2, F2 = _sphere(1.2, center=(0.1, 0, 0), subdivisions=2)
    a = metro_distance(V1, F1, V2, F2, n_samples=5000, seed=7)
    b = metro_distance(V1, F1, V2, F2, n_samples=5000, seed=7)
    c = metro_distance(V1, F1, V2, F2, n_samples=5000, seed=8)
    assert a == b and a != c


def test_metro_distances_are_exact_point_to_triangle_distances():
    # a crumpled grid, with thin and near-degenerate triangles like a generated patch's, against a sphere: the
    # directional means must be what an independent exact closest-point search (trimesh) gives for the same samples
    rng = np.random.default_rng(0)
    u, v = np.meshgrid(np.linspace(-0.6, 0.6, 30), np.linspace(-0.6, 0.6, 30))
    Vg = np.stack([u.ravel(), v.ravel(), 0.2 * rng.normal(size=u.size)], 1)
    idx = np.arange(900).reshape(30, 30)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    Fg = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    Vs, Fs = _sphere(0.8, subdivisions=3)
    r = metro_distance(Vg, Fg, Vs, Fs, n_samples=3000, seed=3)
    draw = np.random.default_rng(3)
    samples = [
        trimesh.sample.sample_surface(trimesh.Trimesh(V, F, process=False), 3000, seed=draw)[0]
        for V, F in ((Vg, Fg), (Vs, Fs))
    ]
    _, d12, _ = trimesh.proximity.closest_point(trimesh.Trimesh(Vs, Fs, process=False), samples[0])
    _, d21, _ = trimesh.proximity.closest_point(trimesh.Trimesh(Vg, Fg, process=False), samples[1])
    assert r.mean_12 == pytest.approx(d12.mean(), rel=1e-6) and r.mean_21 == pytest.approx(d21.mean(), rel=1e-6)
    assert r.max == pytest.approx(max(d12.max(), d21.max()), rel=1e-6)


def test_chamfer_x1e3_is_1000_times_losses_chamfer_distance():
    g = torch.Generator().manual_seed(0)
    x, y = torch.rand(3, 700, 3, generator=g), torch.rand(3, 500, 3, generator=g)
    expected = 1000 * chamfer_distance(x.double(), y.double()).loss.numpy()
    assert np.allclose(chamfer_x1e3(x, y), expected)
    assert chamfer_x1e3(x[1].numpy(), y[1].numpy()) == pytest.approx(expected[1])
    # n_points draws that many of each set: the same as Chamfer on that draw, and seed-reproducible.
    sub = chamfer_x1e3(x[0], y[0], n_points=400, seed=1)
    assert sub == chamfer_x1e3(x[0], y[0], n_points=400, seed=1) and sub != pytest.approx(expected[0], rel=1e-6)
    assert abs(sub - expected[0]) < 0.5 * expected[0]


def test_fscore_at_uses_losses_fscore_on_squared_distances():
    g = torch.Generator().manual_seed(0)
    x, y = torch.rand(2, 400, 3, generator=g), torch.rand(2, 300, 3, generator=g)
    r = chamfer_distance(x.double(), y.double())
    assert np.allclose(fscore_at(x, y, threshold=0.005), fscore(r.dist_xy, r.dist_yx, 0.005).numpy())
    pts = x[0].numpy()
    assert fscore_at(pts, pts) == 1.0
    # Shifted by 0.03 every point is within squared distance 0.0009 < 0.001 of its original; shifted far, none is.
    assert fscore_at(pts + [0.03, 0, 0], pts) > 0.99 and fscore_at(pts + [10, 0, 0], pts) == 0.0


def _similarity(angle_deg, axis, scale, translation):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    R = trimesh.transformations.rotation_matrix(np.radians(angle_deg), axis)[:3, :3]
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = scale * R, translation
    return M


def test_icp_similarity_recovers_rotation_scale_and_translation_of_a_non_symmetric_shape():
    rng = np.random.default_rng(0)
    # An anisotropic, skewed cloud: no symmetry for ICP to slide along.
    u = rng.random((1500, 3))
    target = np.stack([u[:, 0], 0.6 * u[:, 1] ** 2, 0.3 * u[:, 2] + 0.2 * u[:, 0] ** 3], axis=1)
    T = _similarity(20, (1, 2, 0.5), 1.3, (0.1, -0.05, 0.2))
    source = (target @ T[:3, :3].T + T[:3, 3])[rng.permutation(len(target))]
    aligned, M = icp_similarity(source, target)
    assert np.allclose(M, np.linalg.inv(T), atol=1e-4)
    assert np.allclose(np.cbrt(np.linalg.det(M[:3, :3])), 1 / 1.3, atol=1e-5)
    assert np.allclose(aligned, source @ M[:3, :3].T + M[:3, 3])
    assert chamfer_x1e3(aligned, target) < 1e-6


def test_icp_similarity_aligns_independent_surface_samples_as_in_single_view_evaluation():
    # Prediction and ground truth are different samples of one surface (a box with a ball on one corner).
    shape = trimesh.util.concatenate(
        [
            trimesh.creation.box(extents=(1.0, 0.6, 0.3)),
            trimesh.creation.icosphere(radius=0.2).apply_translation((0.4, 0.2, 0.2)),
        ]
    )
    gt, _ = trimesh.sample.sample_surface(shape, 2500, seed=0)
    pred, _ = trimesh.sample.sample_surface(shape, 2500, seed=1)
    T = _similarity(15, (0, 1, 1), 0.8, (0.0, 0.1, -0.1))
    aligned, M = icp_similarity(pred @ T[:3, :3].T + T[:3, 3], gt)
    assert np.abs(M @ T - np.eye(4)).max() < 0.01
    assert chamfer_x1e3(aligned, gt) <= 1.01 * chamfer_x1e3(pred, gt)


def test_oracle_psr_meshes_ground_truth_points_and_subsamples_with_a_seed():
    rng = np.random.default_rng(0)
    g = rng.normal(size=(20_000, 3))
    points = g / np.linalg.norm(g, axis=1, keepdims=True)
    V, F = _sphere()
    few = oracle_psr(points, points, n_points=2500, seed=0, depth=6)
    again = oracle_psr(points, points, n_points=2500, seed=0, depth=6)
    every = oracle_psr(points, points, n_points=None, depth=6)
    assert np.array_equal(few[0], again[0]) and len(few[0]) != len(every[0])
    for Vo, Fo in (few, every):
        assert trimesh.Trimesh(Vo, Fo, process=False).is_watertight
        assert metro_distance(Vo, Fo, V, F, n_samples=10_000, seed=0).mean < 0.005


def test_bad_inputs_raise_value_errors_that_name_the_problem():
    V, F = _sphere(subdivisions=1)
    with pytest.raises(ValueError, match="NaN or Inf"):
        metro_distance(np.full_like(V, np.nan), F, V, F)
    with pytest.raises(ValueError, match="outside"):
        metro_distance(V, F, V, F + 1000)
    with pytest.raises(ValueError, match=r"\[m, 3\]"):
        metro_distance(V, F[:, :2], V, F)
    with pytest.raises(ValueError, match="zero surface area"):
        metro_distance(np.zeros((3, 3)), np.array([[0, 1, 2]]), V, F)
    with pytest.raises(ValueError, match=r"\[N, 3\] or \[B, N, 3\]"):
        chamfer_x1e3(np.zeros((10, 2)), np.zeros((10, 2)))
    with pytest.raises(ValueError, match="fewer than n_points"):
        chamfer_x1e3(np.zeros((10, 3)), np.zeros((10, 3)), n_points=20)
    with pytest.raises(ValueError, match="both"):
        chamfer_x1e3(np.zeros((2, 10, 3)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        icp_similarity(np.zeros((10, 2)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="4x4"):
        icp_similarity(V, V, initial=np.eye(3))
    with pytest.raises(ValueError, match="zero-length"):
        oracle_psr(V, np.zeros_like(V))


def test_log_area_ratio_compares_each_face_with_its_own_patch_and_ignores_a_uniform_scale():
    # patch 0: two triangles of areas 1 and 3 (mean 2); patch 1: one triangle, its own mean
    V = np.array(
        [[0, 0, 0], [1, 0, 0], [0, 2, 0], [5, 0, 0], [6, 0, 0], [5, 6, 0], [9, 0, 0], [9, 1, 0], [9, 0, 7]],
        dtype=np.float64,
    )
    F = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    ids = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1])
    expected = [-1.0, np.log2(1.5), 0.0]
    np.testing.assert_allclose(log_area_ratio(V, F, ids), expected, atol=1e-12)
    q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    np.testing.assert_allclose(log_area_ratio(4.0 * V @ q.T + 1.0, F, ids), expected, atol=1e-12)
    with pytest.raises(ValueError, match=r"patch_ids must be \[9\] non-negative integers"):
        log_area_ratio(V, F, ids[:-1])
    with pytest.raises(ValueError, match="patch_ids"):
        log_area_ratio(V, F, ids.astype(float))
