"""atlasnet_lib.checks: one InputError whose message names the input and what is wrong with it."""

import numpy as np
import pytest
import torch

from atlasnet_lib import checks
from atlasnet_lib.checks import InputError


def test_input_error_is_a_value_error_so_existing_handlers_still_catch_it():
    with pytest.raises(ValueError):
        checks.points(np.zeros((4, 2)))


@pytest.mark.parametrize("make", [np.asarray, lambda v: torch.tensor(v, dtype=torch.float64)], ids=["numpy", "torch"])
def test_good_points_pass_through_unchanged_as_float64(make):
    values = [[0.5, -1.0, 2.0], [3.0, 4.0, 5.25], [1e-8, 0.0, -7.0]]
    out = checks.points(make(values), "cloud")
    assert isinstance(out, np.ndarray) and out.dtype == np.float64
    np.testing.assert_array_equal(out, values)


def test_a_float64_array_is_returned_without_a_copy():
    arr = np.random.default_rng(0).random((10, 3))
    assert checks.points(arr) is arr


def test_a_float32_torch_tensor_keeps_its_exact_values():
    t = torch.randn(100, 3)
    np.testing.assert_array_equal(checks.points(t).astype(np.float32), t.numpy())


@pytest.mark.parametrize("make", [np.asarray, torch.tensor], ids=["numpy", "torch"])
def test_wrong_shape_names_the_input_and_the_shape_it_got(make):
    with pytest.raises(InputError) as info:
        checks.points(make(np.zeros((10, 2))), "chair.obj: points")
    assert str(info.value) == "chair.obj: points must be [N, 3], got [10, 2]"
    with pytest.raises(InputError, match=r"uv must be \[N, 2\], got \[5\]"):
        checks.points(make(np.zeros(5)), "uv", dims=2)


@pytest.mark.parametrize("make", [np.asarray, torch.tensor], ids=["numpy", "torch"])
def test_nan_and_inf_are_counted_and_the_first_bad_row_named(make):
    arr = np.zeros((10, 3))
    arr[3, 1] = np.nan
    arr[7, 0] = np.inf
    arr[8] = -np.inf
    with pytest.raises(InputError) as info:
        checks.points(make(arr), "scan")
    assert str(info.value) == "scan has 3 of 10 points non-finite (NaN or Inf); the first is point 3"


def test_non_numeric_dtypes_are_refused_with_their_dtype():
    with pytest.raises(InputError, match="must hold numbers, got dtype <U1"):
        checks.points(np.array([["a", "b", "c"]]), "labels")
    with pytest.raises(InputError, match="must hold numbers, got dtype bool"):
        checks.points(np.ones((4, 3), bool), "mask")
    with pytest.raises(InputError, match="ragged is not an array"):
        checks.points([[0, 0, 0], [1, 1]], "ragged")


def test_too_few_points_says_how_many_there_are_and_are_needed():
    with pytest.raises(InputError, match=r"two.xyz: points has too few points \(2\), need at least 3 points"):
        checks.points(np.zeros((2, 3)), "two.xyz: points", min_count=3)
    assert checks.points(np.zeros((0, 2)), "uv", dims=2, min_count=0).shape == (0, 2)


def test_batches_are_accepted_only_when_asked_and_the_bad_item_is_named():
    batch = np.zeros((2, 5, 3))
    with pytest.raises(InputError, match=r"must be \[N, 3\], got \[2, 5, 3\]"):
        checks.points(batch, "pred")
    assert checks.points(torch.zeros(2, 5, 3), "pred", batch=True).shape == (2, 5, 3)
    batch[1, 4, 2] = np.nan
    with pytest.raises(InputError, match="1 of 10 points non-finite .*the first is point 4 of item 1"):
        checks.points(batch, "pred", batch=True)
    with pytest.raises(InputError, match=r"pred must be \[N, 3\] or \[B, N, 3\], got \[2, 5, 2\]"):
        checks.points(np.zeros((2, 5, 2)), "pred", batch=True)


def test_extra_columns_such_as_normals_are_dropped_only_when_allowed():
    data = np.arange(24.0).reshape(4, 6)
    np.testing.assert_array_equal(checks.points(data, "cloud.npy", extra_columns=True), data[:, :3])
    with pytest.raises(InputError, match=r"\[N, 3\], got \[4, 6\]"):
        checks.points(data, "cloud.npy")
    with pytest.raises(InputError, match=r"\[N, 3\] \(further columns, e.g. normals, are ignored\), got \[4, 2\]"):
        checks.points(data[:, :2], "cloud.npy", extra_columns=True)


def test_normals_are_made_unit_and_their_count_and_zero_length_checked():
    n = checks.normals(torch.tensor([[0.0, 0.1, 0.0], [3.0, 0.0, 4.0]]), 2)
    np.testing.assert_allclose(n, [[0, 1, 0], [0.6, 0, 0.8]])
    with pytest.raises(InputError, match="oracle: normals: 2 normals for 3 points"):
        checks.normals(np.ones((2, 3)), 3, "oracle: normals")
    with pytest.raises(InputError, match="1 zero-length normal.*the first is normal 1"):
        checks.normals(np.array([[1.0, 0, 0], [0, 0, 0]]), 2)


TETRA_V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int32)


@pytest.mark.parametrize("make", [np.asarray, torch.tensor], ids=["numpy", "torch"])
def test_a_good_mesh_passes_through_unchanged(make):
    V, F = checks.mesh(make(TETRA_V), make(TETRA_F), "tetra")
    assert V.dtype == np.float64 and F.dtype == np.int64
    np.testing.assert_array_equal(V, TETRA_V)
    np.testing.assert_array_equal(F, TETRA_F)


def test_a_face_index_out_of_range_names_the_first_bad_face():
    F = TETRA_F.copy()
    F[2, 1] = 4
    F[3, 0] = -1
    with pytest.raises(InputError) as info:
        checks.mesh(TETRA_V, F, "cow.obj")
    assert str(info.value) == (
        "cow.obj: F indexes vertices outside [0, 4) in 2 of 4 faces; the first is face 2 [0, 4, 2]"
    )


@pytest.mark.parametrize(
    "F, message",
    [
        (TETRA_F[:, :2], r"cow.obj: F must be \[m, 3\] vertex indices \(one row per triangle\), got \[4, 2\]"),
        (TETRA_F.astype(float), "cow.obj: F must hold integer vertex indices, got dtype float64"),
        (np.zeros((0, 3), int), r"cow.obj: F has no triangles \(an empty mesh\)"),
    ],
)
def test_bad_faces_name_the_problem(F, message):
    with pytest.raises(InputError, match=message):
        checks.mesh(TETRA_V, F, "cow.obj")


def test_mesh_vertices_are_checked_as_points_and_named_v():
    V = TETRA_V.copy()
    V[2, 2] = np.nan
    with pytest.raises(
        InputError,
        match=r"^cow.obj: V has 1 of 4 points non-finite \(NaN or Inf\); the first is "
        "point 2$",
    ):
        checks.mesh(V, TETRA_F, "cow.obj")
    with pytest.raises(InputError, match=r"^V must be \[N, 3\], got \[4, 2\]$"):
        checks.mesh(TETRA_V[:, :2], TETRA_F)
    with pytest.raises(InputError, match=r"too few points \(2\), need at least 3"):
        checks.mesh(TETRA_V[:2], TETRA_F[:0], "psr", min_vertices=3)


def test_faces_may_be_empty_only_when_asked():
    assert checks.faces(np.zeros((0, 3), int), 5, allow_empty=True).shape == (0, 3)
    with pytest.raises(InputError, match="no triangles"):
        checks.faces(np.zeros((0, 3), int), 5)
