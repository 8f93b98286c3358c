"""Orientation found, not asked: the 24 candidate rotations, their names, and a search that recovers a known
rotation of a real test shape (or one that fits at least as well), the same way for the same seed."""

import itertools

import numpy as np
import pytest
import torch

from atlasnet_lib.inputs import AXES, frame_rotation
from atlasnet_lib.orientation import ROTATIONS, axis_name, rotation_axes, search_orientation

CHECKPOINT = "checkpoints/laptop/ae_25patches.pt"  # relative to the clone, where the suite runs (marker "checkout")
FAST = dict(steps=5, keep=4, n_points=500)  # a few seconds on 2 cores; the shipped defaults are measured in benchmarks/


def test_rotations_are_the_24_distinct_proper_axis_aligned_rotations_identity_first():
    assert ROTATIONS.shape == (24, 3, 3)
    assert np.array_equal(ROTATIONS[0], np.eye(3))
    assert len({R.tobytes() for R in ROTATIONS}) == 24
    for R in ROTATIONS:
        assert np.array_equal(R @ R.T, np.eye(3))
        assert np.isclose(np.linalg.det(R), 1.0)
        assert set(np.abs(R).sum(0)) == {1.0} and set(np.unique(R)) <= {-1.0, 0.0, 1.0}
    # a group: closed under products, so every file frame is one of them away from every other
    products = {(A @ B).tobytes() for A, B in itertools.product(ROTATIONS, ROTATIONS)}
    assert products == {R.tobytes() for R in ROTATIONS}


@pytest.mark.parametrize("trained_on", ["objects", "humans"])
def test_up_and_front_names_give_back_the_rotation_through_frame_rotation(trained_on):
    for R in ROTATIONS:
        up, front = rotation_axes(R, trained_on)
        assert up in AXES and front in AXES
        back = frame_rotation(up, front, trained_on)
        assert np.array_equal(np.eye(3) if back is None else back, R), (up, front)
    assert rotation_axes(np.eye(3), trained_on)[0] == "y"


def test_axis_name_refuses_a_vector_that_is_not_an_axis():
    assert axis_name([0, 0, -1]) == "-z"
    with pytest.raises(ValueError, match="axis-aligned"):
        axis_name([1, 1, 0])


@pytest.fixture(scope="module")
def turned_shape(data_caches):
    """(model, the first CC0 test shape in the network's frame [2500, 3], the same points in a Z-up file facing
    +X, the rotation taking that file back)."""
    from atlasnet_lib.api import load
    from atlasnet_lib.data import ShapeNetDataset

    model = load(CHECKPOINT)

    cfg = model.cfg
    ds = ShapeNetDataset(split="test", n_points=cfg.n_input_points, seed=cfg.seed)
    canonical = ds[0]["points"].numpy()
    true = frame_rotation("z", "x", "objects")
    return model.eval(), canonical, canonical @ true, true  # file point = true.T @ canonical point


def _refined_fit(model, points: np.ndarray, rotation: np.ndarray) -> float:
    """The in-sample Chamfer after a short refinement in the frame ``rotation`` gives: what the search compares."""
    from atlasnet_lib.losses import chamfer_distance
    from atlasnet_lib.refine import RefineConfig, refine

    target = torch.from_numpy((points @ rotation.T).astype(np.float32))
    r = refine(model, target, RefineConfig(steps=FAST["steps"], seed=0), progress=False)
    return chamfer_distance(r.points()[None], target[None]).loss.item()


@pytest.mark.checkout
def test_search_finds_a_known_rotation_of_a_test_shape_or_one_that_fits_as_well(turned_shape):
    model, _, file_points, true = turned_shape
    found = search_orientation(model, file_points, seed=0, progress=False, **FAST)
    assert found.rotation.shape == (3, 3) and found.seconds > 0
    assert np.array_equal(found.rotation, ROTATIONS[found.index])
    assert (found.up, found.front) == rotation_axes(found.rotation, "objects")
    true_index = int(np.flatnonzero((ROTATIONS == true).all((1, 2)))[0])
    assert np.isfinite(found.scores).sum() == FAST["keep"]  # the rest were pruned by their feed-forward fit
    if found.index != true_index:
        # chosen by the fit alone: whatever it chose fits the input at least as well as the true frame would
        assert found.scores[found.index] <= found.scores[true_index]
        assert _refined_fit(model, file_points, found.rotation) <= _refined_fit(model, file_points, true) * 1.05
    # and it is not the frame the file came in
    assert found.index != 0


@pytest.mark.checkout
def test_search_is_deterministic_for_a_seed_and_leaves_the_model_as_it_was(turned_shape):
    model, _, file_points, _ = turned_shape
    state = {k: v.clone() for k, v in model.state_dict().items()}
    model.train()
    runs = [search_orientation(model, file_points, seed=s, progress=False, **FAST) for s in (1, 1)]
    assert model.training  # the caller's mode is back
    model.eval()
    assert runs[0].index == runs[1].index
    assert np.array_equal(runs[0].scores, runs[1].scores)
    assert np.array_equal(runs[0].feed_forward, runs[1].feed_forward)
    assert all(torch.equal(state[k], v) for k, v in model.state_dict().items())


def test_search_refuses_points_that_are_not_a_cloud():
    from atlasnet_lib.config import preset
    from atlasnet_lib.models import build_model

    cfg = preset("laptop").replace(
        n_patches=2, latent_dim=16, decoder_widths=(16,), encoder_widths=(8, 16), n_input_points=50, n_points=40
    )
    model = build_model(cfg).eval()
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        search_orientation(model, np.zeros((10, 2)))
    with pytest.raises(ValueError, match="keep"):
        search_orientation(model, np.random.default_rng(0).normal(size=(50, 3)), keep=0)
