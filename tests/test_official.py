"""load_official: a network.pth + options.json from the official AtlasNet trainer becomes a network here that gives
the same latent codes and the same points; every bad input is one CheckpointError naming the file and the problem.

The official modules below are a minimal re-implementation of github.com/ThibaultGROUEIX/AtlasNet (master, commit
c9aba65): model/model_blocks.py (PointNet, Mapping2Dto3D, Identity, get_activation), model/atlasnet.py (Atlasnet: an
nn.ModuleList of primitives) and model/model.py (EncoderDecoder), with their attribute -- hence state-dict key --
names. Template sampling is left out: both networks decode the template points the test gives them.
"""

import json
import types

import numpy as np
import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F

from atlasnet_lib.checkpoints import CheckpointError
from atlasnet_lib.official import load_official
from atlasnet_lib.templates import sphere_samples

# --- the official modules ---------------------------------------------------------------------------------------


class Identity(nn.Module):
    def __init__(self, *args, **kwargs):
        super().__init__()

    def forward(self, input):
        return input


def get_activation(argument):
    return {
        "relu": F.relu,
        "sigmoid": torch.sigmoid,
        "softplus": F.softplus,
        "logsigmoid": F.logsigmoid,
        "softsign": F.softsign,
        "tanh": torch.tanh,
    }[argument]


class PointNet(nn.Module):
    def __init__(self, nlatent=1024, dim_input=3):
        super().__init__()
        self.conv1 = nn.Conv1d(dim_input, 64, 1)
        self.conv2 = nn.Conv1d(64, 128, 1)
        self.conv3 = nn.Conv1d(128, nlatent, 1)
        self.lin1 = nn.Linear(nlatent, nlatent)
        self.lin2 = nn.Linear(nlatent, nlatent)
        self.bn1 = nn.BatchNorm1d(64)
        self.bn2 = nn.BatchNorm1d(128)
        self.bn3 = nn.BatchNorm1d(nlatent)
        self.bn4 = nn.BatchNorm1d(nlatent)
        self.bn5 = nn.BatchNorm1d(nlatent)
        self.nlatent = nlatent

    def forward(self, x):  # [B, 3, N]
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.relu(self.bn2(self.conv2(x)))
        x = self.bn3(self.conv3(x))
        x, _ = torch.max(x, 2)
        x = x.view(-1, self.nlatent)
        x = F.relu(self.bn4(self.lin1(x).unsqueeze(-1)))
        x = F.relu(self.bn5(self.lin2(x.squeeze(2)).unsqueeze(-1)))
        return x.squeeze(2)


class Mapping2Dto3D(nn.Module):
    def __init__(self, opt):
        super().__init__()
        self.opt = opt
        # The official Atlasnet.__init__ sets torch.nn.BatchNorm1d = Identity with remove_all_batchNorms (after
        # the encoder is built); the same effect here without patching torch.
        norm = Identity if opt.remove_all_batchNorms else nn.BatchNorm1d
        self.conv1 = nn.Conv1d(opt.dim_template, opt.bottleneck_size, 1)
        self.conv2 = nn.Conv1d(opt.bottleneck_size, opt.hidden_neurons, 1)
        self.conv_list = nn.ModuleList(
            [nn.Conv1d(opt.hidden_neurons, opt.hidden_neurons, 1) for _ in range(opt.num_layers)]
        )
        self.last_conv = nn.Conv1d(opt.hidden_neurons, 3, 1)
        self.bn1 = norm(opt.bottleneck_size)
        self.bn2 = norm(opt.hidden_neurons)
        self.bn_list = nn.ModuleList([norm(opt.hidden_neurons) for _ in range(opt.num_layers)])
        self.activation = get_activation(opt.activation)

    def forward(self, x, latent):
        x = self.conv1(x) + latent
        x = self.activation(self.bn1(x))
        x = self.activation(self.bn2(self.conv2(x)))
        for i in range(self.opt.num_layers):
            x = self.activation(self.bn_list[i](self.conv_list[i](x)))
        return self.last_conv(x)


class Atlasnet(nn.Module):
    def __init__(self, opt):
        super().__init__()
        self.opt = opt
        self.decoder = nn.ModuleList([Mapping2Dto3D(opt) for _ in range(opt.nb_primitives)])

    def forward(self, latent_vector, input_points):  # input_points: one [B or 1, dim, P] per primitive
        return torch.cat(
            [
                self.decoder[i](input_points[i], latent_vector.unsqueeze(2)).unsqueeze(1)
                for i in range(self.opt.nb_primitives)
            ],
            dim=1,
        ).contiguous()  # [B, K, 3, P]


class EncoderDecoder(nn.Module):
    def __init__(self, opt):
        super().__init__()
        self.encoder = PointNet(nlatent=opt.bottleneck_size)
        self.decoder = Atlasnet(opt)
        self.eval()


# --- what the official trainer writes ----------------------------------------------------------------------------


def official_options(**overrides) -> dict:
    """options.json as the official trainer dumps it: the argparse defaults of auxiliary/argument_parser.py, the
    fields the trainer adds, minus ``device`` (trainer_abstract.dump_stats pops it)."""
    opt = {
        "no_learning": False,
        "train_only_encoder": False,
        "batch_size": 32,
        "batch_size_test": 32,
        "workers": 0,
        "nepoch": 150,
        "start_epoch": 149,
        "random_seed": False,
        "lrate": 1e-6,
        "lr_decay_1": 120,
        "lr_decay_2": 140,
        "lr_decay_3": 145,
        "run_single_eval": False,
        "demo": False,
        "normalization": "UnitBall",
        "shapenet13": False,
        "SVR": False,
        "sample": True,
        "class_choice": ["airplane"],
        "number_points": 2500,
        "number_points_eval": 2500,
        "random_rotation": False,
        "data_augmentation_axis_rotation": False,
        "data_augmentation_random_flips": False,
        "random_translation": False,
        "anisotropic_scaling": False,
        "id": "0",
        "env": "Atlasnet2025-01-01T00:00:00",
        "visdom_port": 8890,
        "http_port": 8891,
        "dir_name": "log/2025-01-01T00:00:00",
        "demo_input_path": "./doc/pictures/plane_input_demo.png",
        "reload_decoder_path": "",
        "reload_model_path": "",
        "num_layers": 2,
        "hidden_neurons": 512,
        "loop_per_epoch": 1,
        "nb_primitives": 1,
        "template_type": "SPHERE",
        "multi_gpu": [0],
        "remove_all_batchNorms": False,
        "bottleneck_size": 1024,
        "activation": "relu",
        "no_metro": False,
        "date": "2025-01-01 00:00:00",
        "dim_template": 3,
        "log_path": "log/2025-01-01T00:00:00/log.txt",
        "optimizer_path": "log/2025-01-01T00:00:00/optimizer.pth",
        "model_path": "log/2025-01-01T00:00:00/network.pth",
        "reload_optimizer_path": "",
        "training_media_path": "log/2025-01-01T00:00:00/training_media",
    }
    opt.update(overrides)
    opt["dim_template"] = {"SQUARE": 2, "SPHERE": 3}.get(opt["template_type"], opt["dim_template"])
    return opt


def randomized(net: nn.Module, seed: int) -> nn.Module:
    """Random weights and random, non-trivial batch-norm affine parameters and running statistics."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, (nn.Conv1d, nn.Linear)):
                bound = 1.5 / m.weight[0].numel() ** 0.5
                m.weight.copy_((torch.rand(m.weight.shape, generator=g) * 2 - 1) * bound)
                m.bias.copy_(torch.randn(m.bias.shape, generator=g) * 0.1)
            elif isinstance(m, nn.BatchNorm1d):
                m.weight.copy_(0.5 + torch.rand(m.weight.shape, generator=g))
                m.bias.copy_(0.2 * torch.randn(m.bias.shape, generator=g))
                m.running_mean.copy_(0.3 * torch.randn(m.running_mean.shape, generator=g))
                m.running_var.copy_(0.5 + 1.5 * torch.rand(m.running_var.shape, generator=g))
                m.num_batches_tracked.fill_(int(torch.randint(1, 10_000, (1,), generator=g)))
    return net.eval()


def official_run(folder, data_parallel=False, seed=0, **overrides):
    """An official network with random weights and its options, saved as the trainer saves them."""
    options = official_options(**overrides)
    net = randomized(EncoderDecoder(types.SimpleNamespace(**options)), seed)
    folder.mkdir(parents=True, exist_ok=True)
    # The trainer saves nn.DataParallel(EncoderDecoder).state_dict(): keys prefixed with "module.".
    torch.save((nn.DataParallel(net) if data_parallel else net).state_dict(), folder / "network.pth")
    (folder / "options.json").write_text(json.dumps(options))
    return net, options


def assert_one_error(excinfo, *fragments):
    """One CheckpointError, not chained onto another exception, whose message holds every fragment."""
    err = excinfo.value
    assert type(err) is CheckpointError
    assert err.__cause__ is None and (err.__context__ is None or err.__suppress_context__), "a chained error"
    for fragment in fragments:
        assert fragment in str(err), (fragment, str(err))


SMALL = {"bottleneck_size": 16, "hidden_neurons": 12}

CASES = {
    "square-3-patches": dict(
        template_type="SQUARE", nb_primitives=3, num_layers=2, activation="relu", number_points=30, data_parallel=False
    ),
    "sphere-1-patch-dataparallel": dict(
        template_type="SPHERE",
        nb_primitives=1,
        num_layers=1,
        activation="softplus",
        number_points=40,
        data_parallel=True,
    ),
    "square-no-decoder-batchnorm": dict(
        template_type="SQUARE",
        nb_primitives=2,
        num_layers=0,
        activation="tanh",
        remove_all_batchNorms=True,
        number_points=20,
        data_parallel=True,
    ),
}


@pytest.mark.parametrize("case", CASES.values(), ids=CASES.keys())
def test_converted_network_gives_the_official_latents_and_points(tmp_path, case):
    case = dict(case)
    official, options = official_run(tmp_path / "run", case.pop("data_parallel"), **SMALL, **case)
    model = load_official(tmp_path / "run" / "network.pth")
    assert not model.training

    g = torch.Generator().manual_seed(1)
    B, N, K = 4, 64, options["nb_primitives"]
    P = options["number_points"] // K
    points = torch.rand(B, N, 3, generator=g) * 2 - 1
    if options["template_type"] == "SQUARE":
        samples = torch.rand(B, K, P, 2, generator=g)
    else:
        samples = sphere_samples(B, P, generator=g)
    with torch.no_grad():
        want_latent = official.encoder(points.transpose(1, 2))
        want = official.decoder(want_latent, [samples[:, k].transpose(1, 2) for k in range(K)]).transpose(2, 3)
        got, got_latent = model(points, samples, with_latent=True)
    assert got.shape == (B, K, P, 3)
    assert want.abs().max() > 0.05 and want_latent.abs().max() > 0.05  # a network that computes something
    torch.testing.assert_close(got_latent, want_latent, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(model.encode(points), want_latent, rtol=1e-5, atol=1e-5)


def test_one_template_draw_for_the_whole_batch_decodes_as_officially(tmp_path):
    """The official training step decodes one [1, d, P] draw for every shape of the batch."""
    official, _ = official_run(tmp_path, template_type="SQUARE", nb_primitives=2, number_points=20, **SMALL)
    model = load_official(tmp_path)
    g = torch.Generator().manual_seed(2)
    latent = torch.rand(3, 16, generator=g)
    draw = torch.rand(1, 2, 10, 2, generator=g)
    with torch.no_grad():
        want = official.decoder(latent, [draw[:, k].transpose(1, 2) for k in range(2)]).transpose(2, 3)
        got = model.decode(latent, draw.expand(3, -1, -1, -1))
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_folder_gives_the_network_its_options_describe_and_keeps_them(tmp_path):
    _, options = official_run(
        tmp_path,
        data_parallel=True,
        template_type="SQUARE",
        nb_primitives=5,
        number_points=250,
        num_layers=3,
        activation="softplus",
        nepoch=40,
        batch_size=16,
        lr_decay_1=20,
        lr_decay_2=30,
        lr_decay_3=35,
        data_augmentation_random_flips=True,
        class_choice=["chair", "table"],
        **SMALL,
    )
    model = load_official(tmp_path)
    cfg = model.cfg
    assert (cfg.template, cfg.n_patches, cfg.latent_dim, cfg.decoder_widths) == ("square", 5, 16, (16, 12, 12, 12, 12))
    assert (cfg.latent_injection, cfg.output_activation, cfg.activation) == ("add", "none", "softplus")
    assert (cfg.batch_norm, cfg.encoder_batch_norm, cfg.n_points, cfg.n_input_points) == (True, True, 250, 250)
    assert (cfg.epochs, cfg.batch_size, cfg.lr_steps, cfg.random_flips) == (40, 16, (20, 30, 35), True)
    assert model.record.source == "official" and model.record.precision == "fp32"
    assert model.record.training["options"] == options
    assert model.record.categories == ["chair", "table"]
    mesh = model.generate_mesh(torch.zeros(16), 100)  # the converted network meshes like any other
    assert mesh.vertices.shape == (5 * 20, 3)


# --- bad input: one clear error each -----------------------------------------------------------------------------


def test_missing_options_json_is_one_error_naming_it(tmp_path):
    official_run(tmp_path, **SMALL)
    (tmp_path / "options.json").unlink()
    with pytest.raises(CheckpointError) as excinfo:
        load_official(tmp_path / "network.pth")
    assert_one_error(excinfo, str(tmp_path / "options.json"), "missing")


def test_folder_without_network_pth_is_one_error(tmp_path):
    with pytest.raises(CheckpointError) as excinfo:
        load_official(tmp_path)
    assert_one_error(excinfo, str(tmp_path), "network.pth")


def test_options_json_that_is_not_json_is_one_error(tmp_path):
    official_run(tmp_path, **SMALL)
    (tmp_path / "options.json").write_text("{'nb_primitives': 1")
    with pytest.raises(CheckpointError) as excinfo:
        load_official(tmp_path)
    assert_one_error(excinfo, "options.json", "JSON")


@pytest.mark.parametrize(
    "name, value", [("hidden_neurons", None), ("nb_primitives", "25"), ("remove_all_batchNorms", 0)]
)
def test_missing_or_mistyped_option_is_one_error_naming_it(tmp_path, name, value):
    _, options = official_run(tmp_path, **SMALL)
    if value is None:
        del options[name]
    else:
        options[name] = value
    (tmp_path / "options.json").write_text(json.dumps(options))
    with pytest.raises(CheckpointError) as excinfo:
        load_official(tmp_path)
    assert_one_error(excinfo, "options.json", repr(name))


def test_missing_key_is_one_error_naming_it(tmp_path):
    official_run(tmp_path, data_parallel=True, template_type="SQUARE", nb_primitives=2, number_points=20, **SMALL)
    state = torch.load(tmp_path / "network.pth", weights_only=True)
    del state["module.decoder.decoder.1.bn_list.0.running_var"]
    torch.save(state, tmp_path / "network.pth")
    with pytest.raises(CheckpointError) as excinfo:
        load_official(tmp_path)
    assert_one_error(excinfo, str(tmp_path / "network.pth"), "missing keys", "decoder.decoder.1.bn_list.0.running_var")


def test_weights_of_another_shape_are_one_error_naming_key_and_shapes(tmp_path):
    official_run(tmp_path, **SMALL)
    options = json.loads((tmp_path / "options.json").read_text())
    options["hidden_neurons"] = 10  # options.json of another run beside this network.pth
    (tmp_path / "options.json").write_text(json.dumps(options))
    with pytest.raises(CheckpointError) as excinfo:
        load_official(tmp_path)
    assert_one_error(
        excinfo, "network.pth", "wrong shapes", "decoder.decoder.0.conv2.weight (12, 16, 1) (expected (10, 16, 1))"
    )


def test_single_view_options_are_refused(tmp_path):
    official_run(tmp_path, SVR=True, **SMALL)
    with pytest.raises(CheckpointError) as excinfo:
        load_official(tmp_path)
    assert_one_error(excinfo, "options.json", "single-view (SVR)", "auto-encoders")


def test_image_encoder_weights_are_refused(tmp_path):
    """An SVR network.pth (ResNet-18 keys) beside an auto-encoder's options."""
    official_run(tmp_path, **SMALL)
    state = torch.load(tmp_path / "network.pth", weights_only=True)
    state = {k: v for k, v in state.items() if not k.startswith("encoder.")}
    state.update(
        {
            "encoder.conv1.weight": torch.zeros(64, 3, 7, 7),
            "encoder.layer1.0.conv1.weight": torch.zeros(64, 64, 3, 3),
            "encoder.fc.weight": torch.zeros(16, 512),
            "encoder.fc.bias": torch.zeros(16),
        }
    )
    torch.save(state, tmp_path / "network.pth")
    with pytest.raises(CheckpointError) as excinfo:
        load_official(tmp_path)
    assert_one_error(excinfo, "network.pth", "single-view (SVR)")


def _whole_module(path):
    torch.save(nn.Linear(2, 2), path)


NOT_STATE_DICTS = {
    "text-file": lambda path: path.write_text("not a network\n"),
    "short-text-file": lambda path: path.write_text("hello"),  # torch.load raises a bare KeyError here
    "random-bytes": lambda path: path.write_bytes(bytes(range(256)) * 4),
    "empty-file": lambda path: path.write_bytes(b""),
    "list-of-tensors": lambda path: torch.save([torch.zeros(3)], path),
    "optimizer-state": lambda path: torch.save(torch.optim.Adam(nn.Linear(2, 2).parameters()).state_dict(), path),
    "pickled-module": _whole_module,
}


@pytest.mark.parametrize("write", NOT_STATE_DICTS.values(), ids=NOT_STATE_DICTS.keys())
def test_file_that_is_not_a_state_dict_is_one_error(tmp_path, write):
    official_run(tmp_path, **SMALL)
    write(tmp_path / "network.pth")
    with pytest.raises(CheckpointError) as excinfo:
        load_official(tmp_path / "network.pth")
    assert_one_error(excinfo, str(tmp_path / "network.pth"))


def test_pickled_module_is_refused_naming_its_class(tmp_path):
    official_run(tmp_path, **SMALL)
    _whole_module(tmp_path / "network.pth")
    with pytest.raises(CheckpointError) as excinfo:
        load_official(tmp_path)
    assert_one_error(excinfo, "network.pth", "torch.nn.modules.linear.Linear", "not a plain state dict")


@pytest.mark.parametrize(
    "overrides, fragment",
    [
        (dict(activation="sigmoid"), "'activation' = 'sigmoid' cannot be represented"),
        (dict(template_type="SPHERE", nb_primitives=2, number_points=20), "2 SPHERE primitives cannot be represented"),
    ],
    ids=["sigmoid-activation", "two-spheres"],
)
def test_official_option_without_counterpart_is_one_error_naming_it(tmp_path, overrides, fragment):
    official_run(tmp_path, **SMALL, **overrides)
    with pytest.raises(CheckpointError) as excinfo:
        load_official(tmp_path)
    assert_one_error(excinfo, "options.json", fragment)


def test_an_load_reads_an_official_run_and_reconstructs_with_it(tmp_path):
    import atlasnet_lib as an

    official_run(tmp_path / "run", template_type="SQUARE", nb_primitives=4, number_points=400, **SMALL)
    for path in (tmp_path / "run", tmp_path / "run" / "network.pth"):
        model = an.load(path)
        assert model.record.source == "official" and model.has_surface and not model.reads_images
    cloud = np.random.default_rng(0).normal(size=(3000, 3))
    result = an.reconstruct(model, cloud, n_points=400, refine=2)
    assert result.faces is not None and np.isfinite(result.vertices).all()
