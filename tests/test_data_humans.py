"""The anny body set: sizes, split, the 50 test bodies unchanged since the 300-body set, exact correspondences,
quantisation bound, stored normalisation, determinism, topology without inner parts."""

import numpy as np
import pytest
import trimesh

from atlasnet_lib.data import HumansDataset, humans, load_humans
from atlasnet_lib.data.paths import cache_root
from atlasnet_lib.data.sampling import sample_surface
from atlasnet_lib.data.transforms import normalization_params


@pytest.fixture(scope="module")
def bodies(data_caches):
    return load_humans()


@pytest.fixture(scope="module")
def anny():
    return humans.load_anny()


@pytest.fixture(scope="module")
def old_set():
    """Vertices [300, V, 3] of the 300-body set, from its file when an earlier version left it in the cache, else
    re-posed from its parameters (sample_parameters(300, 0)) the way that version built it."""
    legacy = cache_root() / "humans" / "anny_300_seed0.npz"
    if legacy.is_file():
        with np.load(legacy) as z:
            return z["vertices"]
    model = humans.load_anny()
    ph, rv = humans.sample_parameters(300, seed=0)
    return np.concatenate([humans.pose_bodies(model, ph[s : s + 64], rv[s : s + 64]) for s in range(0, 300, 64)])


def test_body_set_has_2300_bodies_split_2250_50(bodies):
    assert bodies["vertices"].shape == (2300, 13348, 3) and int(bodies["n_train"]) == 2250
    train, test = HumansDataset(split="train"), HumansDataset(split="test")
    assert len(train) >= 2000 and len(train) == 2250 and len(test) == 50
    assert test.body_ids == list(range(250, 300)) and [r.name for r in test.records][:2] == ["anny_250", "anny_251"]
    assert train.body_ids == [*range(250), *range(300, 2300)]


def test_test_bodies_are_the_300_body_sets_bodies_250_to_299_bitwise(bodies, old_set, anny):
    ph, rv = humans.sample_parameters(300, seed=0)
    test = bodies["test_ids"]
    assert np.array_equal(bodies["phenotypes"][test], ph[250:].astype(np.float32))
    assert np.array_equal(bodies["rotvecs_degrees"][test], rv[250:].astype(np.float32))
    assert np.array_equal(bodies["vertices"][test], old_set[250:300])
    ds = HumansDataset(split="test")
    assert all(np.array_equal(ds.raw_mesh(i)[0], old_set[250 + i].astype(np.float64)) for i in range(50))
    # and posed fresh from the 300-body set's parameters, in another batch than the build's
    k = [250, 271, 299]
    assert np.array_equal(humans.pose_bodies(anny, ph[k], rv[k]), bodies["vertices"][k])
    # the first 250 training bodies are the 300-body set's training bodies (to the quantisation step)
    assert np.array_equal(bodies["phenotypes"][:250], ph[:250].astype(np.float32))
    assert np.abs(bodies["vertices"][:250] - old_set[:250]).max() <= humans.MAX_QUANTIZATION_ERROR


def test_no_test_body_is_in_the_training_split(bodies):
    train, test = bodies["train_ids"], bodies["test_ids"]
    assert not set(train.tolist()) & set(test.tolist()) and len(train) + len(test) == len(bodies["vertices"])
    params = np.concatenate([bodies["phenotypes"], bodies["rotvecs_degrees"].reshape(len(bodies["phenotypes"]), -1)], 1)
    assert not {p.tobytes() for p in params[train]} & {p.tobytes() for p in params[test]}
    # no training body within 1 cm (largest coordinate difference, 100 vertices) of a test body
    sub = np.random.default_rng(0).choice(bodies["vertices"].shape[1], 100, replace=False)
    V = bodies["vertices"][:, sub]
    gap = np.array([np.abs(V[train] - V[t]).max(axis=(1, 2)).min() for t in test])
    assert gap.min() > 0.01


def test_extra_bodies_share_the_ranges_and_the_test_bodies_lie_inside_them(bodies):
    ph, rv = bodies["phenotypes"], bodies["rotvecs_degrees"]
    lo, hi = np.array(list(humans.PHENOTYPE_RANGES.values()), np.float32).T
    assert ((ph >= lo) & (ph <= hi)).all()
    for j, bone in enumerate(humans.POSED_BONES):
        r = np.array(humans.JOINT_RANGES[bone.split(".")[0]], np.float32)
        if bone.endswith(".R"):
            r[1:] = -r[1:, ::-1]
        assert ((rv[:, j] >= r[:, 0] - 1e-4) & (rv[:, j] <= r[:, 1] + 1e-4)).all(), bone
    flat = np.concatenate([ph, rv.reshape(len(ph), -1)], 1)
    # the extras cover the ranges the test bodies were drawn from (all but a sliver at either end)
    extra, base_test = flat[300:], flat[bodies["test_ids"]]
    margin = 0.02 * np.ptp(flat, 0)
    assert (base_test >= extra.min(0) - margin).all() and (base_test <= extra.max(0) + margin).all()
    # same distribution: the extra stream's means match the base set's to within sampling noise
    base = flat[:300]
    assert (np.abs(extra.mean(0) - base.mean(0)) <= 4 * base.std(0) / np.sqrt(len(base)) + 1e-6).all()


def test_anny_correspondences_are_exact_up_to_the_quantisation_step(bodies, anny):
    # Stored vertex i of body k is anny's vertex i for body k's stored parameters: re-posing reproduces it, up to
    # the parameters' float32 rounding (< 1e-5 m) plus, for training bodies, the quantisation step.
    assert np.array_equal(bodies["faces"], anny.faces.numpy())
    k = [0, 137, 299, 300, 1777, 2299]
    again = humans.pose_bodies(
        anny, bodies["phenotypes"][k].astype(np.float64), bodies["rotvecs_degrees"][k].astype(np.float64)
    )
    err = np.abs(again - bodies["vertices"][k]).max(axis=(1, 2))
    assert err.max() < humans.MAX_QUANTIZATION_ERROR + 1e-5 and err[2] < 1e-5  # 299: a test body, lossless


def test_quantisation_error_is_at_most_0_0305_mm(bodies):
    assert humans.MAX_QUANTIZATION_ERROR == 2.0**-15 and humans.MAX_QUANTIZATION_ERROR * 1e3 < 0.0306
    assert 0 < float(bodies["quantization_max_error_m"]) <= humans.MAX_QUANTIZATION_ERROR
    V = np.random.default_rng(0).uniform(-1.99, 1.99, (4, 1000, 3)).astype(np.float32)
    q = humans.quantize(V)
    assert q.dtype == np.int16 and np.abs(humans.dequantize(q) - V).max() <= humans.MAX_QUANTIZATION_ERROR
    assert np.array_equal(humans.dequantize(q), (q.astype(np.float64) * humans.VERTEX_STEP).astype(np.float32))
    # the byte-split residual coding is lossless, wrap-around included
    q[0, :5] = 32767
    q[1, :5] = -32767
    assert np.array_equal(humans._unpack(*humans._pack(q)), q)
    with pytest.raises(ValueError):
        humans.quantize(np.array([[2.5, 0, 0]]))


def test_stored_normalisation_is_what_normalization_of_computes(bodies, old_set):
    F = bodies["faces"].astype(np.int64)
    for mode in ("UnitBall", "BoundingBox"):
        test = HumansDataset(split="test", normalization=mode)
        for i in range(50):
            # the 300-body set's dataset computed this lazily from its own float32 vertices
            center, scale = normalization_params(
                sample_surface(old_set[250 + i].astype(np.float64), F, 30000, np.random.default_rng(0))[0], mode
            )
            c, s = test.normalization_of(i)
            assert np.array_equal(c, center) and s == scale and type(s) is float
        train = HumansDataset(split="train", normalization=mode)
        lazy = HumansDataset(split="train", normalization=mode)
        lazy._stored_params = None
        for i in (0, 249, 250, 2249):
            (c, s), (c2, s2) = train.normalization_of(i), lazy.normalization_of(i)
            assert np.array_equal(c, c2) and s == s2


def test_body_parameters_are_deterministic_by_seed():
    a, b = humans.sample_parameters(10, seed=1), humans.sample_parameters(10, seed=1)
    c = humans.sample_parameters(10, seed=2)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and not np.array_equal(a[0], c[0])
    # extra bodies: deterministic, a prefix of a longer stream, and not the base set's stream
    e5, e8 = humans.extra_parameters(5, seed=0), humans.extra_parameters(8, seed=0)
    assert np.array_equal(e5[0], e8[0][:5]) and np.array_equal(e5[1], e8[1][:5])
    assert not np.isin(e8[0], humans.sample_parameters(300, seed=0)[0]).any()
    assert not np.array_equal(e5[0], humans.extra_parameters(5, seed=1)[0])


def test_a_smaller_set_built_again_is_the_same_bodies(bodies, tmp_path):
    # Deterministic build, fixed quantisation grid, prefix-stable extra stream: the 310-body set's bodies are
    # bodies 0..309 of the default set, bit for bit, normalisation included.
    humans.build_humans(tmp_path, n=310)
    small = load_humans(tmp_path, n=310, build=False)
    assert np.array_equal(small["vertices"], bodies["vertices"][:310])
    assert np.array_equal(small["test_ids"], bodies["test_ids"]) and len(small["train_ids"]) == 260
    for key in ("phenotypes", "rotvecs_degrees", "normalization_UnitBall", "normalization_BoundingBox"):
        assert np.array_equal(small[key], bodies[key][:310]), key
    with pytest.raises(ValueError):
        humans.build_humans(tmp_path, n=299)


def test_bodies_are_one_closed_surface_without_eyes_or_mouth_parts(bodies):
    tm = trimesh.Trimesh(bodies["vertices"][0], bodies["faces"], process=False)
    assert tm.is_watertight and len(tm.split(only_watertight=False)) == 1


def test_bodies_are_y_up_adults_of_varied_height(bodies):
    V = bodies["vertices"]
    heights = np.ptp(V[:, :, 1], axis=1)
    # Vertical extent includes raised hands, hence up to ~2.3 m for tall people.
    assert heights.min() > 1.2 and heights.max() < 2.5 and heights.std() > 0.05
    assert (np.ptp(V[:, :, 1], axis=1) > np.ptp(V[:, :, 2], axis=1)).all()


def test_human_items_carry_normalised_ground_truth_in_correspondence(data_caches):
    ds = HumansDataset(split="test", normalization="UnitBall")
    a, b = ds[0], ds[1]
    assert a["vertices"].shape == b["vertices"].shape == (13348, 3)
    assert np.array_equal(a["faces"], b["faces"])
    V, F = ds.ground_truth_mesh(0)
    assert np.allclose(a["vertices"].numpy(), V, atol=1e-5)
    _, dist, _ = trimesh.proximity.closest_point(trimesh.Trimesh(V, F, process=False), a["points"].numpy()[:300])
    assert dist.max() < 1e-4
    tr = HumansDataset(split="train")
    assert tr.vertices.dtype == np.int16 and tr.vertices is HumansDataset(split="train").vertices  # one copy
    item = tr[2249]
    assert item["name"] == "anny_2299" and np.abs(item["points"].numpy()).max() <= 1 + 1e-4
