"""Networks: the batched K-patch decoder equals a per-patch loop; sizes match the architectures claimed."""

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F

from atlasnet_lib.config import AtlasNetConfig, preset
from atlasnet_lib.models import (
    AtlasNet,
    PatchDecoder,
    PointNetEncoder,
    PointsBaseline,
    ResNet18Encoder,
    build_model,
    count_parameters,
)


class LoopPatch(nn.Module):
    """One patch MLP written the way the official code writes it: Conv1d layers on [B, C, P], concatenated input
    (paper) or latent added after layer 1 (official master)."""

    def __init__(self, d, latent, widths, injection, bn, out_tanh):
        super().__init__()
        first_in = d + latent if injection == "concat" else d
        dims = (first_in, *widths, 3)
        self.convs = nn.ModuleList(nn.Conv1d(a, b, 1) for a, b in zip(dims[:-1], dims[1:]))
        self.bns = nn.ModuleList(nn.BatchNorm1d(w) for w in widths) if bn else None
        self.injection, self.out_tanh, self.d = injection, out_tanh, d

    def forward(self, x, z):  # x [B, d, P], z [B, L]
        if self.injection == "concat":
            x = torch.cat([x, z[:, :, None].expand(-1, -1, x.shape[2])], dim=1)
        for i, conv in enumerate(self.convs):
            x = conv(x)
            if i == 0 and self.injection == "add":
                x = x + z[:, :, None]
            if i < len(self.convs) - 1:
                x = F.relu(self.bns[i](x) if self.bns is not None else x)
        return torch.tanh(x) if self.out_tanh else x


def _loop_copy(dec: PatchDecoder, k: int) -> LoopPatch:
    ref = LoopPatch(
        dec.template_dim, dec.latent_dim, dec.widths, dec.latent_injection, dec.batch_norm, dec.output_tanh
    ).double()
    with torch.no_grad():
        for i, conv in enumerate(ref.convs):
            w = dec.weights[i][k]
            if i == 0 and dec.latent_injection == "concat":
                w = torch.cat([w, dec.latent_weight[k]], dim=1)
            conv.weight.copy_(w[:, :, None])
            conv.bias.copy_(dec.biases[i][k])
        if dec.batch_norm:
            for i, (bn, width) in enumerate(zip(ref.bns, dec.widths)):
                bn.weight.copy_(dec.bn_weights[i][k * width : (k + 1) * width])
                bn.bias.copy_(dec.bn_biases[i][k * width : (k + 1) * width])
    return ref


@pytest.mark.parametrize(
    "injection, widths, bn, out",
    [
        ("concat", (35, 17, 8), True, "tanh"),
        ("add", (32, 16, 16, 16), True, "none"),
        ("concat", (20, 10), False, "none"),
    ],
)
@pytest.mark.parametrize("d", [2, 3])
def test_batched_decoder_equals_per_patch_loop(injection, widths, bn, out, d):
    torch.manual_seed(0)
    K, B, P, L = 4, 3, 11, 32
    dec = PatchDecoder(K, d, L, widths, injection, bn, "relu", out).double()
    with torch.no_grad():  # non-trivial BN affine parameters so a mis-sliced (k, c) would show
        for p in getattr(dec, "bn_weights", []):
            p.uniform_(0.5, 1.5)
        for p in getattr(dec, "bn_biases", []):
            p.uniform_(-0.5, 0.5)
    refs = [_loop_copy(dec, k) for k in range(K)]
    samples = torch.rand(B, K, P, d, dtype=torch.float64, requires_grad=True)
    z = torch.randn(B, L, dtype=torch.float64, requires_grad=True)
    for train in (True, False):
        dec.train(train)
        for r in refs:
            r.train(train)
        ours = dec(samples, z)
        theirs = torch.stack([refs[k](samples[:, k].transpose(1, 2), z).transpose(1, 2) for k in range(K)], 1)
        assert ours.shape == (B, K, P, 3)
        assert torch.allclose(ours, theirs, atol=1e-10, rtol=1e-9)
        g = torch.randn_like(ours)
        ga = torch.autograd.grad(ours, (samples, z, dec.weights[1]), g)
        gb = torch.autograd.grad(theirs, (samples, z), g, retain_graph=True)
        assert torch.allclose(ga[0], gb[0], atol=1e-10) and torch.allclose(ga[1], gb[1], atol=1e-10)
        w1_ref = torch.stack(
            [torch.autograd.grad(theirs, refs[k].convs[1].weight, g, retain_graph=True)[0][..., 0] for k in range(K)]
        )
        assert torch.allclose(ga[2], w1_ref, atol=1e-10)
    if bn:  # running statistics were updated per (patch, channel) exactly like the loop's BatchNorm1d
        for k in range(K):
            w = widths[0]
            assert torch.allclose(dec.running_mean_0[k * w : (k + 1) * w], refs[k].bns[0].running_mean)
            assert torch.allclose(dec.running_var_0[k * w : (k + 1) * w], refs[k].bns[0].running_var)


def _mlp_params(dims, bn_widths=()):
    return sum(a * b + b for a, b in zip(dims[:-1], dims[1:])) + sum(2 * w for w in bn_widths)


def test_paper_preset_has_the_papers_architecture_and_parameter_count():
    cfg = preset("paper")
    model = build_model(cfg)
    # Decoder (paper sec. 4.2 and official v1 PointGenCon): per patch 1026 -> 1026 -> 513 -> 256 -> 3, BN on the
    # three hidden layers, 25 patches.
    per_patch = _mlp_params((1026, 1026, 513, 256, 3), (1026, 513, 256))
    assert count_parameters(model.decoder) == 25 * per_patch == 42_912_450
    # PointNet: convs 3-64-128-1024 with BN, then two Linear(1024, 1024) with BN.
    encoder = _mlp_params((3, 64, 128, 1024), (64, 128, 1024)) + 2 * _mlp_params((1024, 1024), (1024,))
    assert count_parameters(model.encoder) == encoder
    assert count_parameters(model) == encoder + 25 * per_patch
    out = model.eval()(torch.rand(2, 2500, 3))
    assert out.shape == (2, 25, 100, 3) and out.abs().max() <= 1  # tanh output


def test_official_preset_adds_latent_after_first_layer():
    cfg = preset("official")
    dec = build_model(cfg).decoder
    per_patch = _mlp_params((2, 1024, 512, 512, 512, 3), (1024, 512, 512, 512))
    assert count_parameters(dec) == 25 * per_patch
    assert not hasattr(dec, "latent_weight")


def test_points_baseline_matches_paper_sizes_and_normal_length():
    cfg = preset("paper", model="points")
    model = build_model(cfg).eval()
    head = _mlp_params((1024, 1024, 512, 256), (1024, 512, 256)) + 256 * 7500 + 7500
    assert count_parameters(model) - count_parameters(model.encoder) == head
    assert model(torch.rand(2, 2500, 3)).shape == (2, 2500, 3)
    withn = PointsBaseline(preset("laptop", model="points", predict_normals=True, n_points=300)).eval()
    out = withn(torch.rand(2, 500, 3))
    assert out.shape == (2, 300, 6)
    assert torch.allclose(out[..., 3:].norm(dim=-1), torch.full((2, 300), 0.1), atol=1e-6)


def test_resnet18_encoder_has_resnet18_size_and_takes_224_rgb():
    enc = ResNet18Encoder(latent_dim=1024).eval()
    # torchvision resnet18 has 11,689,512 parameters with its 1000-way classifier (513,000 of them).
    assert count_parameters(enc) == 11_689_512 - 513_000 + 512 * 1024 + 1024
    assert enc(torch.rand(2, 3, 224, 224)).shape == (2, 1024)
    with pytest.raises(ValueError, match="RGB"):
        enc(torch.rand(2, 4, 224, 224))


def test_single_view_atlasnet_uses_resnet_encoder():
    cfg = preset("laptop", encoder="resnet18", n_patches=5, n_points=250)
    model = AtlasNet(cfg).eval()
    assert isinstance(model.encoder, ResNet18Encoder)
    assert model(torch.rand(1, 3, 224, 224)).shape == (1, 5, 50, 3)


def test_sphere_template_decoder_takes_3d_points():
    cfg = preset("laptop", template="sphere", n_patches=1)
    model = AtlasNet(cfg).eval()
    assert model.decoder.template_dim == 3
    assert model(torch.rand(2, 1000, 3)).shape == (2, 1, 2500, 3)


def test_pointnet_equals_the_official_conv1d_formulation():
    torch.manual_seed(0)
    enc = PointNetEncoder(48, (16, 32)).double().train()
    convs = [nn.Conv1d(fc.in_features, fc.out_features, 1).double() for fc in enc.point_layers]
    bns = [nn.BatchNorm1d(fc.out_features).double() for fc in enc.point_layers]
    with torch.no_grad():
        for conv, layer in zip(convs, enc.point_layers):
            conv.weight.copy_(layer.weight[:, :, None])
            conv.bias.copy_(layer.bias)
    pts = torch.randn(3, 50, 3, dtype=torch.float64)
    x = pts.transpose(1, 2)
    for i, (conv, bn) in enumerate(zip(convs, bns)):
        x = bn(conv(x))
        if i < len(convs) - 1:
            x = F.relu(x)
    x = x.max(dim=2).values
    for fc, bn in zip(enc.fcs, enc.fc_bns):
        x = F.relu(bn(fc(x)))
    assert torch.allclose(enc(pts), x, atol=1e-12)


def test_pointnet_pools_a_wider_feature_than_its_latent_when_asked():
    cfg = preset("laptop", encoder_pool_dim=96, latent_dim=32, decoder_widths=(32, 16), n_points=100)
    enc = build_model(cfg).encoder
    assert enc.point_layers[-1].out_features == 96 and enc.fcs[0].in_features == 96
    assert enc.eval()(torch.rand(2, 50, 3)).shape == (2, 32)
    default = build_model(cfg.replace(encoder_pool_dim=0)).encoder  # 0: pool latent_dim features, as before
    assert default.point_layers[-1].out_features == 32


def test_pointnet_rejects_wrong_shape_with_clear_error():
    with pytest.raises(ValueError, match=r"\[B, N, 3\]"):
        PointNetEncoder(64)(torch.rand(2, 3, 100))


def test_forward_is_deterministic_with_a_seeded_generator():
    torch.manual_seed(0)
    model = build_model(preset("laptop", n_patches=5, n_points=100)).eval()
    x = torch.rand(2, 200, 3)
    a = model(x, generator=torch.Generator().manual_seed(3))
    b = model(x, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a, b)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("template", "torus", "template"),
        ("latent_injection", "mul", "latent_injection"),
        ("decoder_widths", (100, 50), "decoder_widths\\[0\\] must equal latent_dim"),
        ("n_patches", 0, "n_patches"),
    ],
)
def test_config_rejects_bad_values_naming_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        preset("laptop", **{field: value})


def test_config_rejects_unknown_fields_and_presets():
    with pytest.raises(ValueError, match="unknown AtlasNetConfig field"):
        preset("laptop", n_patchs=5)
    with pytest.raises(ValueError, match="unknown preset"):
        preset("huge")
    cfg = preset("paper")
    assert AtlasNetConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize("fc_norm", ["layer", "none"])
def test_encoder_fc_layers_without_batch_norm_encode_a_shape_independently_of_its_batch(fc_norm):
    torch.manual_seed(0)
    enc = PointNetEncoder(32, (16, 32), batch_norm=False, fc_norm=fc_norm).train()
    shapes = torch.randn(4, 100, 3)
    alone, together = enc(shapes[:1]), enc(shapes)[:1]
    torch.testing.assert_close(alone, together)
    batch = PointNetEncoder(32, (16, 32), batch_norm=True, fc_norm="batch").train()
    assert not torch.allclose(batch(shapes[:2])[:1], batch(shapes)[:1])  # batch statistics: the batch matters
    with pytest.raises(ValueError, match="encoder_fc_norm"):
        preset("laptop", encoder_fc_norm="group")


def test_resnet_with_group_norm_encodes_an_image_independently_of_its_batch():
    torch.manual_seed(0)
    enc = ResNet18Encoder(16, width=4, norm="group").train()
    assert not any(isinstance(m, nn.BatchNorm2d) for m in enc.modules())
    images = torch.rand(3, 3, 32, 32)
    torch.testing.assert_close(enc(images[:1]), enc(images)[:1])
    torch.testing.assert_close(enc.eval()(images), enc.train()(images))  # no running statistics either
    batch = ResNet18Encoder(16, width=4).train()
    assert not torch.allclose(batch(images[:2])[:1], batch(images)[:1])
    with pytest.raises(ValueError, match="resnet_norm"):
        preset("laptop", resnet_norm="layer")


@pytest.mark.parametrize("model", ["atlasnet", "points"])
def test_latent_noise_perturbs_the_decoded_code_only_while_training(model):
    cfg = preset(
        "laptop",
        model=model,
        latent_noise=0.1,
        n_patches=4,
        n_points=64,
        n_input_points=64,
        baseline_widths=(32, 32, 16),
    )
    torch.manual_seed(0)
    net = build_model(cfg)
    clean = build_model(cfg.replace(latent_noise=0.0))
    clean.load_state_dict(net.state_dict())
    x = torch.randn(4, 64, 3)
    samples = torch.rand(4, 4, 16, 2)
    run = (lambda m: m(x, samples=samples)) if model == "atlasnet" else (lambda m: m(x))
    net.eval(), clean.eval()
    torch.testing.assert_close(run(net), run(clean))  # evaluation reads the code as it is
    net.train(), clean.train()
    assert not torch.allclose(run(net), run(clean))
    with pytest.raises(ValueError, match="latent_noise"):
        preset("laptop", latent_noise=-0.1)
