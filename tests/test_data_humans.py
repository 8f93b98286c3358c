"""The anny body set: sizes, split, exact correspondences, determinism, topology without inner parts."""
import numpy as np
import trimesh

from atlasnet_lib.data import HumansDataset, load_humans
from atlasnet_lib.data import humans


def test_body_set_has_300_bodies_split_250_50(data_caches):
    d = load_humans()
    assert d["vertices"].shape == (300, 13348, 3) and int(d["n_train"]) == 250
    assert len(HumansDataset(split="train")) == 250 and len(HumansDataset(split="test")) == 50


def test_anny_correspondences_are_exact(data_caches):
    # Stored vertex i of body k is anny's vertex i for body k's stored parameters: re-posing reproduces it.
    d = load_humans()
    model = humans.load_anny()
    assert np.array_equal(d["faces"], model.faces.numpy())
    k = [0, 137, 299]
    again = humans.pose_bodies(model, d["phenotypes"][k].astype(np.float64), d["rotvecs_degrees"][k].astype(np.float64))
    assert np.abs(again - d["vertices"][k]).max() < 1e-5


def test_body_parameters_are_deterministic_by_seed():
    a, b, c = humans.sample_parameters(10, seed=1), humans.sample_parameters(10, seed=1), humans.sample_parameters(10, seed=2)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and not np.array_equal(a[0], c[0])


def test_bodies_are_one_closed_surface_without_eyes_or_mouth_parts(data_caches):
    d = load_humans()
    tm = trimesh.Trimesh(d["vertices"][0], d["faces"], process=False)
    assert tm.is_watertight and len(tm.split(only_watertight=False)) == 1


def test_bodies_are_y_up_adults_of_varied_height(data_caches):
    V = load_humans()["vertices"]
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
