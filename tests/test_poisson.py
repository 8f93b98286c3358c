"""PSR meshing route (paper section 4.3 and the Points baseline + normals): ray shooting, Poisson, augmentation."""

import numpy as np
import pytest
import trimesh

from atlasnet_lib.metrics import metro_distance
from atlasnet_lib.poisson import (
    fibonacci_directions,
    poisson_reconstruct,
    psr_mesh_from_generated,
    psr_mesh_from_points,
    ray_shot_points,
    tangent_plane_augment,
)

# Depth 6 (a 64^3 grid) keeps each PSR around a second on 2 cores; the sphere tests still measure a metro of
# ~0.0003-0.0007, well inside their 0.005 bound.
DEPTH = 6


def _sphere(subdivisions=4):
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(s.vertices), np.asarray(s.faces)


def _square(corner, u, v, n=8, flip=False):
    """An open n x n-vertex grid patch spanning corner + [0,1] u + [0,1] v."""
    a, b = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    V = np.asarray(corner) + a.reshape(-1, 1) * np.asarray(u) + b.reshape(-1, 1) * np.asarray(v)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    k = (i * n + j).ravel()
    F = np.concatenate([np.stack([k, k + n, k + n + 1], 1), np.stack([k, k + n + 1, k + 1], 1)])
    return V, (F[:, ::-1] if flip else F)


def _soup(parts):
    Vs, Fs, offset = [], [], 0
    for V, F in parts:
        Vs.append(V)
        Fs.append(F + offset)
        offset += len(V)
    return np.concatenate(Vs), np.concatenate(Fs)


def _cube_sphere_patches(n=30, gap=0.03):
    """Six open patches (cube faces pushed onto the unit sphere), shrunk so neighbours leave gaps -- like an
    AtlasNet output: not closed, no shared vertices."""
    parts = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            a, b = np.meshgrid(np.linspace(-1 + gap, 1 - gap, n), np.linspace(-1 + gap, 1 - gap, n), indexing="ij")
            P = np.zeros((n * n, 3))
            P[:, axis] = sign
            P[:, (axis + 1) % 3], P[:, (axis + 2) % 3] = a.ravel(), b.ravel()
            _, F = _square([0, 0, 0], [1, 0, 0], [0, 1, 0], n=n, flip=sign < 0)
            parts.append((P / np.linalg.norm(P, axis=1, keepdims=True), F))
    return _soup(parts)


def test_fibonacci_directions_are_one_spiral_about_z_or_about_y():
    z, y = fibonacci_directions(100), fibonacci_directions(100, pole="y")
    assert np.allclose(np.linalg.norm(z, axis=1), 1) and np.allclose(np.linalg.norm(y, axis=1), 1)
    assert np.allclose(z[:, 2], 1 - 2 * (np.arange(100) + 0.5) / 100) and np.array_equal(z[:, 2], y[:, 1])
    turn_to_y = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # x -> x, y -> -z, z -> y
    assert np.allclose(z @ turn_to_y.T, y, atol=1e-12) and not np.array_equal(z @ turn_to_y.T, y)
    # near-uniform: the nearest of 100 directions is never far from any direction
    probe = np.random.default_rng(0).normal(size=(2000, 3))
    probe /= np.linalg.norm(probe, axis=1, keepdims=True)
    assert np.degrees(np.arccos((probe @ z.T).max(1))).max() < 15
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert np.array_equal(fibonacci_directions(100, R), z @ R.T)
    with pytest.raises(ValueError, match="pole"):
        fibonacci_directions(10, pole="x")
    with pytest.raises(ValueError, match="n must be"):
        fibonacci_directions(0)


def test_ray_shot_points_on_a_sphere_lie_on_it_with_outward_normals_and_even_cover():
    V, F = _sphere()
    points, normals, dirs = ray_shot_points(V, F, n_points=20_000, seed=0, return_directions=True)
    assert points.shape == normals.shape == dirs.shape == (20_000, 3)
    r = np.linalg.norm(points, axis=1)
    assert r.min() > 0.998 and r.max() < 1.0 + 1e-6  # on the icosphere's faces (chords sit just inside r=1)
    assert ((normals * points / r[:, None]).sum(1) > 0.9).all()
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert ((normals * dirs).sum(1) < 0).all()
    # Uniform lines give uniform area density on a convex surface: each octant holds ~1/8 of the points.
    octant = (points > 0) @ np.array([1, 2, 4])
    assert np.allclose(np.bincount(octant, minlength=8) / len(points), 1 / 8, atol=0.015)


def test_ray_shot_normals_face_the_ray_origin_on_open_self_intersecting_patches_whatever_the_winding():
    # Two overlapping horizontal squares (one wound the other way) and a vertical one cutting through both.
    V, F = _soup(
        [
            _square([0, 0, 0], [1, 0, 0], [0, 1, 0]),
            _square([0.5, 0, 0.3], [1, 0, 0], [0, 1, 0], flip=True),
            _square([0.75, -0.2, -0.3], [0, 1.4, 0], [0, 0, 0.9]),
        ]
    )
    points, normals, dirs = ray_shot_points(V, F, n_points=5000, seed=1, return_directions=True)
    assert len(points) == 5000
    assert ((normals * dirs).sum(1) < 0).all()
    top = np.abs(points[:, 2] - 0.3) < 1e-9
    # The flipped top patch is seen from above (+z) and, where it overhangs, from below (-z): both signs appear.
    assert (normals[top, 2] > 0.99).sum() > 100 and (normals[top, 2] < -0.99).sum() > 100
    on_some_patch = (np.abs(points[:, 2]) < 1e-9) | top | (np.abs(points[:, 0] - 0.75) < 1e-9)
    assert on_some_patch.all()


def test_ray_shot_points_is_seed_deterministic():
    V, F = _sphere(2)
    a = ray_shot_points(V, F, n_points=1000, seed=3)
    b = ray_shot_points(V, F, n_points=1000, seed=3)
    c = ray_shot_points(V, F, n_points=1000, seed=4)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.allclose(a[0], c[0])


def test_psr_of_ray_shot_sphere_is_closed_outward_and_within_0p005_metro():
    V, F = _sphere()
    points, normals = ray_shot_points(V, F, n_points=20_000, seed=0)
    Vp, Fp = poisson_reconstruct(points, normals, depth=DEPTH)
    mesh = trimesh.Trimesh(Vp, Fp, process=False)
    assert mesh.is_watertight
    assert mesh.volume > 0.9 * 4 / 3 * np.pi  # positive: faces wound outward like the given normals
    assert metro_distance(Vp, Fp, V, F, n_samples=20_000, seed=0).mean < 0.005  # measured ~0.0003-0.0007


def test_poisson_uses_the_given_normals_not_its_own_estimate():
    # Flipping every normal must flip the output's orientation; re-estimated normals would ignore the flip.
    V, F = _sphere(3)
    points, normals = ray_shot_points(V, F, n_points=5000, seed=0)
    vol_out = trimesh.Trimesh(*poisson_reconstruct(points, normals, depth=5), process=False).volume
    vol_in = trimesh.Trimesh(*poisson_reconstruct(points, -normals, depth=5), process=False).volume
    assert vol_out > 3.5 and vol_in < -3.5


def test_psr_mesh_from_generated_closes_open_patches_with_gaps():
    V, F = _cube_sphere_patches()
    assert not trimesh.Trimesh(V, F, process=False).is_watertight
    Vp, Fp = psr_mesh_from_generated(V, F, n_points=20_000, seed=0, depth=DEPTH)
    assert trimesh.Trimesh(Vp, Fp, process=False).is_watertight
    Vs, Fs = _sphere()
    assert metro_distance(Vp, Fp, Vs, Fs, n_samples=20_000, seed=0).mean < 0.005  # measured ~0.0003-0.0007


def test_tangent_plane_augment_keeps_points_in_the_tangent_disk_and_multiplies_count_by_21():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(300, 3))
    normals = 0.1 * rng.normal(size=(300, 3))  # baseline normals have length 0.1: direction is what counts
    aug_p, aug_n = tangent_plane_augment(points, normals, k=20, radius=0.05, seed=0)
    assert aug_p.shape == aug_n.shape == (300 * 21, 3)  # the originals plus 20 new points each
    assert np.array_equal(aug_p[:300], points)
    unit = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = aug_p[300:].reshape(300, 20, 3) - points[:, None]
    assert np.abs((offsets * unit[:, None]).sum(-1)).max() < 1e-12  # in the tangent plane
    dist = np.linalg.norm(offsets, axis=-1)
    assert dist.max() <= 0.05 and dist.max() > 0.045  # within, and filling, the disk
    assert np.allclose(aug_n, np.concatenate([unit, np.repeat(unit, 20, axis=0)]))  # unit, copied per point
    # Default radius: half the median nearest-neighbour spacing, so positive and small.
    auto_p, _ = tangent_plane_augment(points, normals, seed=0)
    assert 0 < np.linalg.norm(auto_p[300:].reshape(300, 20, 3) - points[:, None], axis=-1).max() < 0.5


def test_psr_mesh_from_points_baseline_route_on_2500_oriented_points():
    rng = np.random.default_rng(0)
    g = rng.normal(size=(2500, 3))
    points = g / np.linalg.norm(g, axis=1, keepdims=True)
    Vp, Fp = psr_mesh_from_points(points, 0.1 * points, augment=True, seed=0, depth=DEPTH)
    assert trimesh.Trimesh(Vp, Fp, process=False).is_watertight
    Vs, Fs = _sphere()
    assert metro_distance(Vp, Fp, Vs, Fs, n_samples=10_000, seed=0).mean < 0.005  # measured ~0.0003-0.0007


def test_bad_inputs_raise_value_errors_that_name_the_problem():
    V, F = _sphere(1)
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        ray_shot_points(V[:, :2], F)
    with pytest.raises(ValueError, match="NaN or Inf"):
        ray_shot_points(np.where(np.arange(len(V))[:, None] == 0, np.nan, V), F)
    with pytest.raises(ValueError, match="outside"):
        ray_shot_points(V, F + len(V))
    with pytest.raises(ValueError, match="no ray hit"):
        ray_shot_points(np.zeros((3, 3)), np.array([[0, 1, 2]]))  # a single degenerate face
    with pytest.raises(ValueError, match="too few points"):
        poisson_reconstruct(V[:5], V[:5])
    with pytest.raises(ValueError, match="normals for"):
        poisson_reconstruct(V, V[:-1])
    with pytest.raises(ValueError, match="zero-length"):
        poisson_reconstruct(V, np.zeros_like(V))
    with pytest.raises(ValueError, match="k must be"):
        tangent_plane_augment(V, V, k=-1)
