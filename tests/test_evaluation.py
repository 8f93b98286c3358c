"""The one evaluate: the same figures whatever the batching, each shape's figures beside the means, the network's
modes left as they were, and one clear error for what it cannot measure."""

import pytest
import torch
from helpers import Blobs, tiny

from atlasnet_lib.checks import InputError
from atlasnet_lib.evaluation import evaluate
from atlasnet_lib.losses import chamfer_distance
from atlasnet_lib.models import build_model


def _network(**overrides):
    torch.manual_seed(0)
    return build_model(tiny(**overrides)).eval()


def test_the_means_are_the_means_of_each_shapes_figures_whatever_the_batch():
    model, data = _network(), Blobs(6, 1)
    one, all_at_once = evaluate(model, data, batch_size=1), evaluate(model, data, batch_size=6)
    assert one["n_shapes"] == all_at_once["n_shapes"] == 6
    assert one["chamfer"] == pytest.approx(sum(one["per_shape"]["chamfer"]) / 6, rel=1e-12)
    assert one["chamfer_x1e3"] == pytest.approx(one["chamfer"] * 1e3)
    assert all_at_once["per_shape"]["chamfer"] == pytest.approx(one["per_shape"]["chamfer"], rel=1e-5)
    assert all_at_once["fscore"] == pytest.approx(one["fscore"], abs=1e-6)


def test_a_shapes_figure_is_the_chamfer_of_its_regular_grid_points():
    model, data = _network(), Blobs(3, 1)
    item = data[2]
    with torch.no_grad():
        points = model.predict(item["points"][None])
    expected = chamfer_distance(points, item["points"][None]).loss.item()
    assert evaluate(model, data)["per_shape"]["chamfer"][2] == pytest.approx(expected, rel=1e-6)


def test_the_first_n_shapes_only():
    assert evaluate(_network(), Blobs(5, 1), n_shapes=2)["n_shapes"] == 2


def test_every_layer_keeps_its_mode():
    model = _network()
    model.train()
    model.decoder.eval()  # a frozen decoder inside a network in training, as single-view training has it
    evaluate(model, Blobs(2, 1))
    assert model.training and model.encoder.training and not model.decoder.training


def test_categories_of_a_dataset_object_are_refused():
    with pytest.raises(InputError, match="categories select from a --data spec"):
        evaluate(_network(), Blobs(2, 1), categories=["chair"])


def test_an_empty_dataset_is_one_error():
    with pytest.raises(InputError, match="empty"):
        evaluate(_network(), Blobs(0, 1))


def test_something_else_than_a_network_is_refused():
    with pytest.raises(TypeError, match="evaluate expects one of atlasnet_lib's networks"):
        evaluate(torch.nn.Linear(3, 3), Blobs(2, 1))


@pytest.mark.parametrize(
    "bad, message",
    [
        (dict(n_shapes=0), "n_shapes is a whole number >= 1"),
        (dict(n_shapes=2.5), "n_shapes is a whole number >= 1"),
        (dict(batch_size=0), "batch_size is a whole number >= 1"),
        (dict(n_points=-5), "n_points is a whole number >= 1"),
        (dict(device="gpu"), "device 'gpu' is not a torch device"),
    ],
)
def test_a_bad_count_or_device_is_one_error_naming_it(bad, message):
    with pytest.raises(InputError, match=message):
        evaluate(_network(), Blobs(2, 1), **bad)


def test_a_point_cloud_network_refuses_another_number_of_points():
    with pytest.raises(InputError, match="always outputs its .* points"):
        evaluate(_network(model="points"), Blobs(2, 1), n_points=17)


def test_a_spec_is_opened_only_for_a_train_or_test_split_and_a_list_of_categories():
    model = _network()
    with pytest.raises(InputError, match="split is 'train' or 'test', got 'val'"):
        evaluate(model, "objects", split="val")
    with pytest.raises(InputError, match=r"categories is a list of names, e.g. \['chair'\]"):
        evaluate(model, "objects", categories="chair")
    with pytest.raises(InputError, match="data is a --data spec .* or a dataset of items, got list"):
        evaluate(model, [1, 2])


def test_a_dataset_reports_its_own_split_and_each_shapes_name():
    data = Blobs(3, 1)
    data.split = "train"
    result = evaluate(_network(), data)
    assert result["split"] == "train" and result["per_shape"]["name"] == ["b0", "b1", "b2"]
