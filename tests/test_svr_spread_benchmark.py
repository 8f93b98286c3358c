"""benchmarks/svr_spread.py's variance levers do what they say: averaged encoders, averaged decoded points and
test-time augmentation reduce to the single network when the members are one network."""

import copy
import sys
from pathlib import Path

import pytest
import torch

from atlasnet_lib.config import preset
from atlasnet_lib.models import build_model

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import svr_spread  # noqa: E402


class Renders:
    """Four items of what the objects' test split gives single view: a render and the shape's points."""

    def __init__(self, size: int):
        gen = torch.Generator().manual_seed(0)
        self.items = [{"image": torch.rand(3, size, size, generator=gen), "points": torch.rand(300, 3, generator=gen)}
                      for _ in range(4)]

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


@pytest.fixture
def svr():
    torch.manual_seed(0)
    cfg = preset("laptop", encoder="resnet18", image_size=32, resnet_width=4, n_patches=2, n_points=200,
                 precision="fp32")
    return build_model(cfg).eval(), cfg, Renders(cfg.image_size)


def test_averaging_copies_of_one_network_gives_that_network(svr):
    model, cfg, test = svr
    single = svr_spread.per_shape(model, cfg, test)
    ens = copy.deepcopy(model)
    ens.encoder = svr_spread._Averaged([model.encoder, copy.deepcopy(model.encoder)])
    assert svr_spread.per_shape(ens, cfg, test) == pytest.approx(single, rel=1e-5)
    assert svr_spread.mean_of_points([model, copy.deepcopy(model)], cfg, test) == pytest.approx(single.mean(),
                                                                                                 rel=1e-5)


def test_averaging_two_different_encoders_is_neither_of_them(svr):
    model, cfg, test = svr
    torch.manual_seed(1)
    other = build_model(cfg).eval()
    other.decoder.load_state_dict(model.decoder.state_dict())  # one frozen decoder, two image encoders
    ens = copy.deepcopy(model)
    ens.encoder = svr_spread._Averaged([model.encoder, other.encoder])
    x = torch.rand(2, 3, cfg.image_size, cfg.image_size)
    with torch.no_grad():
        assert torch.allclose(ens.encoder(x), (model.encoder(x) + other.encoder(x)) / 2, atol=1e-6)


def test_colour_permutation_averaging_leaves_a_colour_blind_encoder_unchanged(svr):
    model, cfg, _ = svr
    grey = torch.rand(2, 1, cfg.image_size, cfg.image_size).expand(-1, 3, -1, -1)  # every permutation is itself
    tta = svr_spread._TestTimeAugmented(model.encoder, "colour permutations")
    with torch.no_grad():
        assert torch.allclose(tta(grey), model.encoder(grey), atol=1e-5)


def test_nearest_training_shape_is_zero_for_a_training_shape_and_picks_the_closest():
    gen = torch.Generator().manual_seed(1)
    train = [{"points": torch.rand(200, 3, generator=gen)} for _ in range(3)]
    test = [train[1], {"points": train[2]["points"] + 0.01}]
    got = svr_spread.nearest_training_shape(test, train)
    assert got[0] == 0.0
    each = [svr_spread.chamfer_distance(test[1]["points"][None], t["points"][None]).loss.item() * 1e3 for t in train]
    assert got[1] == pytest.approx(min(each)) and min(each) == each[2]  # its own shifted copy, 0.6 at most
    assert each[2] <= 2 * 3 * 0.01 ** 2 * 1e3 + 1e-9


def test_code_retrieval_of_a_training_render_finds_that_shape(svr):
    model, cfg, train = svr
    torch.manual_seed(1)
    autoencoder = build_model(cfg.replace(encoder="pointnet")).eval()
    probe = svr_spread.code_retrieval(model, cfg, autoencoder, train, train)
    # each training render's own code is the nearest render code: its own shape comes back, exactly
    assert list(probe["nearest_training_render"]) == [0.0] * len(train)
    assert probe["plain"] == pytest.approx(svr_spread.per_shape(model, cfg, train), rel=1e-5)
    assert len(probe["nearest_training_code"]) == len(train) and (probe["nearest_training_code"] > 0).all()
