"""Normalisation and training-time augmentation: the smooth random warp (random_warp) and how normals follow it,
shape mixing's cut and join."""

import numpy as np
import pytest

from atlasnet_lib.config import preset
from atlasnet_lib.data.transforms import augment, join_at_cut, mixing_cut, normalization_params, normalize, smooth_warp


def _sphere_points(n=2000, seed=0):
    p = np.random.default_rng(seed).normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def test_smooth_warp_moves_points_by_about_its_amplitude_and_is_seeded():
    P = _sphere_points()
    a, _ = smooth_warp(P, None, np.random.default_rng(1), 0.05)
    b, _ = smooth_warp(P, None, np.random.default_rng(1), 0.05)
    assert np.array_equal(a, b)
    rms = np.sqrt(((a - P) ** 2).sum(1).mean())
    assert 0.01 < rms < 0.15  # random, so only the order of magnitude
    zero, _ = smooth_warp(P, None, np.random.default_rng(1), 0.0)
    assert np.allclose(zero, P)


def test_smooth_warp_normals_stay_perpendicular_to_the_warped_surface():
    # On the unit sphere the normal is the point; a tangent step t maps to J t (finite difference), and the
    # warped normal must be perpendicular to it.
    P = _sphere_points(500)
    t = np.cross(P, [0.3, 0.5, 0.8])
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    h = 1e-5
    state = np.random.default_rng(3).bit_generator.state
    rngs = [np.random.default_rng(3) for _ in range(2)]
    for r in rngs:
        r.bit_generator.state = state
    W, N = smooth_warp(P, P, rngs[0], 0.1)
    W2, _ = smooth_warp(P + h * t, None, rngs[1], 0.1)
    tangent = (W2 - W) / h
    cos = np.abs((tangent * N).sum(1)) / np.linalg.norm(tangent, axis=1)
    assert np.allclose(np.linalg.norm(N, axis=1), 1)
    assert cos.max() < 1e-4


def test_augment_applies_the_warp_only_when_asked():
    P = _sphere_points(100).astype(np.float32)
    same, _ = augment(P, None, np.random.default_rng(0))
    assert same is P
    warped, normals = augment(P, P, np.random.default_rng(0), random_warp=0.05)
    assert warped.dtype == np.float32 and normals.dtype == np.float32 and not np.allclose(warped, P)


def test_random_warp_is_a_non_negative_amplitude_and_not_for_single_view():
    assert preset("laptop", random_warp=0.05).augmentation["random_warp"] == 0.05
    with pytest.raises(ValueError, match="random_warp"):
        preset("laptop", random_warp=-0.1)
    with pytest.raises(ValueError, match="random_warp"):
        preset("laptop", encoder="resnet18", random_warp=0.05)
    with pytest.raises(ValueError, match="amplitude"):
        smooth_warp(_sphere_points(10), None, np.random.default_rng(0), -1.0)


def _two_shapes(tmp_path, **kw):
    import trimesh

    from atlasnet_lib.data.dataset import Record, ShapeDataset

    files = []
    for name, mesh in (
        ("box", trimesh.creation.box((1.0, 1.0, 1.0))),
        ("ball", trimesh.creation.icosphere(3, radius=0.6)),
    ):
        files.append(tmp_path / f"{name}.obj")
        mesh.export(files[-1])
    records = [Record(f.stem, "thing", mesh=str(f)) for f in files]
    return ShapeDataset(records, n_points=800, **kw)


def test_shape_mixing_joins_parts_of_two_same_category_shapes(tmp_path):
    plain = _two_shapes(tmp_path)
    mixed = _two_shapes(tmp_path, shape_mixing=1.0)
    item = mixed[0]
    P = item["points"].numpy()
    assert P.shape == (800, 3) and item["normals"].shape == (800, 3)
    # normalised to the unit ball: the box is the cube |x|_inf = 1/sqrt(3), the ball the unit sphere
    on_box = np.abs(np.abs(P).max(1) - 3**-0.5) < 0.01
    on_ball = np.abs(np.linalg.norm(P, axis=1) - 1) < 0.01
    assert (on_box | on_ball).all()
    assert on_box.sum() > 50 and on_ball.sum() > 50  # both shapes contribute
    assert np.array_equal(mixed[0]["points"], item["points"])  # seeded: the same (seed, epoch, index), same item
    assert np.array_equal(plain[0]["points"], _two_shapes(tmp_path, shape_mixing=0.0)[0]["points"])


def test_shape_mixing_is_a_probability_and_refused_where_vertices_correspond(tmp_path):
    from atlasnet_lib.data.dataset import Record, ShapeDataset

    with pytest.raises(ValueError, match="shape_mixing"):
        _two_shapes(tmp_path, shape_mixing=1.5)
    with pytest.raises(ValueError, match="shape_mixing"):
        preset("laptop", shape_mixing=-0.1)

    class Registered(ShapeDataset):
        has_correspondences = True

    with pytest.raises(ValueError, match="correspondences"):
        Registered([Record("a", "human", mesh="a.obj")], shape_mixing=0.5)


def test_augment_images_is_seeded_keeps_white_white_and_changes_the_object():
    import torch

    from atlasnet_lib.data.transforms import augment_images

    images = torch.ones(4, 3, 32, 32)
    images[:, 0, 12:20, 12:20] = 0.2  # a dark red-less square on white
    a = augment_images(images, torch.Generator().manual_seed(0))
    b = augment_images(images, torch.Generator().manual_seed(0))
    assert torch.equal(a, b) and a.shape == images.shape
    assert a.min() >= 0 and a.max() <= 1
    assert torch.allclose(a[:, :, :3, :3], torch.ones(4, 3, 3, 3))  # the corners stay background
    assert not torch.allclose(a, images)
    with pytest.raises(ValueError, match="image_augmentation"):
        preset("laptop", image_augmentation=True)  # the point-cloud encoder has no renders
    assert preset("laptop", encoder="resnet18", image_augmentation=True).image_augmentation


def test_single_view_from_an_augmented_auto_encoder_config_names_what_to_switch_off():
    ae = preset("laptop", anisotropic_scaling=True, random_warp=0.05, shape_mixing=0.5)
    with pytest.raises(ValueError, match="random_warp=0.05.*no_shape_augmentation"):
        ae.replace(encoder="resnet18")
    svr = ae.replace(encoder="resnet18", **ae.no_shape_augmentation)
    assert not any(svr.augmentation.values())


def test_set_shape_mixing_off_draws_the_items_a_dataset_without_mixing_draws(tmp_path):
    mixed = _two_shapes(tmp_path, shape_mixing=1.0)
    assert not np.array_equal(mixed[0]["points"], _two_shapes(tmp_path)[0]["points"])
    mixed.set_shape_mixing(0.0)
    assert np.array_equal(mixed[0]["points"], _two_shapes(tmp_path)[0]["points"])
    with pytest.raises(ValueError, match="shape_mixing"):
        mixed.set_shape_mixing(2.0)


def test_normalize_puts_points_in_the_unit_ball_by_their_own_parameters():
    P = (_sphere_points(300) * [2.0, 1.0, 0.5] + [3.0, -1.0, 7.0]).astype(np.float32)
    normalised, center, scale = normalize(P)
    assert normalised.dtype == np.float64
    assert np.allclose(normalised.mean(0), 0) and np.isclose(np.linalg.norm(normalised, axis=1).max(), 1)
    params = normalization_params(P)
    assert np.array_equal(center, params[0]) and scale == params[1]
    assert np.array_equal(normalised, (P - center) / scale)
    box, _, _ = normalize(P, "BoundingBox")
    assert np.isclose(np.abs(box).max(), 1)


def test_mixing_cut_lies_within_both_shapes_extent_and_is_seeded():
    a, b = _sphere_points(200, 1), _sphere_points(200, 2) * 0.5 + 0.3
    axis, cut = mixing_cut(a, b, np.random.default_rng(4))
    assert (axis, cut) == mixing_cut(a, b, np.random.default_rng(4))
    lo, hi = min(a[:, axis].min(), b[:, axis].min()), max(a[:, axis].max(), b[:, axis].max())
    assert lo + 0.25 * (hi - lo) <= cut <= lo + 0.75 * (hi - lo)


def test_join_at_cut_keeps_each_shape_on_its_side_and_says_when_a_side_is_empty():
    a, b = _sphere_points(200, 1), _sphere_points(200, 2) + [0, 0.5, 0]
    P, N = join_at_cut((a, -a), (b, -b), 1, 0.2)
    below = (a[:, 1] < 0.2).sum()
    assert np.array_equal(P, np.r_[a[a[:, 1] < 0.2], b[b[:, 1] >= 0.2]]) and 0 < below < len(P)
    assert np.array_equal(N, -P)  # each point keeps its own normal
    assert join_at_cut((a, a), (b, None), 1, 0.2)[1] is None  # normals only when both have them
    # nothing of a below -1.5: a training item refuses the join, a rendered variant keeps b's side
    assert join_at_cut((a, None), (b, None), 1, -1.5) is None
    P, _ = join_at_cut((a, None), (b, None), 1, -1.5, both_sides=False)
    assert np.array_equal(P, b[b[:, 1] >= -1.5])
    assert join_at_cut((a, None), (b, None), 1, 9.0, both_sides=False) is not None  # all of a, none of b
    assert join_at_cut((a + 9, None), (b, None), 1, 5.0, both_sides=False) is None  # no point on its side
