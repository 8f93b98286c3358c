"""Test-time refinement: it fits the shape (measured on points it never saw), it never changes the shipped network,
and the same seed gives the same result."""

import hashlib

import numpy as np
import pytest
import torch

from atlasnet_lib.api import load
from atlasnet_lib.config import preset
from atlasnet_lib.losses import chamfer_distance
from atlasnet_lib.models import build_model
from atlasnet_lib.refine import RefineConfig, refine, refine_many

CHECKPOINT = "checkpoints/laptop/ae_25patches.pt"  # relative to the clone, where the suite runs (marker "checkout")


@pytest.fixture(scope="module")
def test_shape(data_caches):
    from atlasnet_lib.data import ShapeNetDataset

    model = load(CHECKPOINT)

    cfg = model.cfg
    ds = ShapeNetDataset(split="test", n_points=cfg.n_input_points, seed=cfg.seed)
    return model, ds[0]["points"], torch.from_numpy(ds.held_out_points(0))


def _held_out_chamfer(refined, held_out):
    return chamfer_distance(refined.points()[None], held_out[None]).loss.item()


@pytest.mark.checkout
@pytest.mark.parametrize("what", ["latent", "latent+decoder"])
def test_refinement_lowers_the_chamfer_to_held_out_points_of_an_unseen_shape(test_shape, what):
    model, points, held_out = test_shape
    before = _held_out_chamfer(refine(model, points, RefineConfig(steps=0), progress=False), held_out)
    after = refine(model, points, RefineConfig(steps=40, what=what), progress=False)
    assert _held_out_chamfer(after, held_out) < 0.85 * before
    assert after.losses[-1] < after.losses[0]
    assert len(after.losses) == 41


@pytest.mark.checkout
def test_held_out_points_are_disjoint_from_the_items_points(test_shape, data_caches):
    _, points, held_out = test_shape
    d = torch.cdist(held_out, points).min().item()
    assert d > 0  # no held-out point is one of the encoder's points
    assert held_out.shape == points.shape


@pytest.mark.checkout
def test_refinement_leaves_the_checkpoint_file_and_the_model_unchanged(test_shape):
    model, points, _ = test_shape
    digest = hashlib.sha256(open(CHECKPOINT, "rb").read()).hexdigest()
    state = {k: v.clone() for k, v in model.state_dict().items()}
    flags = [p.requires_grad for p in model.parameters()]
    model.train()
    for what in ("latent", "latent+decoder"):
        refined = refine(model, points, RefineConfig(steps=5, what=what), progress=False)
        assert (refined.model is model) == (what == "latent")
    assert model.training  # the caller's mode is restored
    assert all(torch.equal(state[k], v) for k, v in model.state_dict().items())
    assert [p.requires_grad for p in model.parameters()] == flags
    assert all(p.grad is None for p in model.parameters())
    assert hashlib.sha256(open(CHECKPOINT, "rb").read()).hexdigest() == digest
    model.eval()


def test_same_seed_gives_the_same_refinement_and_another_seed_does_not():
    torch.manual_seed(0)
    cfg = preset("laptop").replace(
        n_patches=4, latent_dim=32, decoder_widths=(32, 16), encoder_widths=(16, 32), n_input_points=300, n_points=200
    )
    model = build_model(cfg).eval()
    points = torch.rand(300, 3) - 0.5
    runs = [
        refine(model, points, RefineConfig(steps=10, what="latent+decoder", seed=s, n_points=200), progress=False)
        for s in (3, 3, 4)
    ]
    assert runs[0].losses == runs[1].losses
    assert torch.equal(runs[0].latent, runs[1].latent)
    assert runs[0].losses != runs[2].losses


def test_points_baseline_refines_its_latent_too():
    torch.manual_seed(0)
    cfg = preset("laptop").replace(
        model="points",
        latent_dim=32,
        decoder_widths=(32,),
        baseline_widths=(32, 32),
        encoder_widths=(16, 32),
        n_input_points=300,
        n_points=200,
    )
    model = build_model(cfg).eval()
    points = torch.rand(300, 3) - 0.5
    refined = refine(model, points, RefineConfig(steps=30, lr=1e-1), progress=False)
    assert refined.points().shape == (200, 3)
    assert refined.losses[-1] < refined.losses[0]


def _small_model(precision="fp32"):
    torch.manual_seed(0)
    cfg = preset("laptop").replace(
        n_patches=4, latent_dim=32, decoder_widths=(32, 16), encoder_widths=(16, 32), n_input_points=300, n_points=200
    )
    model = build_model(cfg).eval()
    model.precision = precision  # where it runs (atlasnet_lib.precision), whatever the CPU
    return model


@pytest.mark.parametrize("what", ["latent", "latent+decoder"])
def test_refine_many_refines_each_shape_as_refine_does_alone(what):
    model = _small_model()
    shapes = [torch.rand(300, 3) - 0.5, torch.rand(300, 3) * 0.5, torch.rand(250, 3) - 0.2]  # two point counts
    config = RefineConfig(steps=8, what=what, n_points=200)
    state = {k: v.clone() for k, v in model.state_dict().items()}
    alone = [refine(model, s, config, progress=False) for s in shapes]
    together = refine_many(model, shapes, config, progress=False, chunk=2)
    assert len(together) == 3
    for a, b in zip(alone, together):
        np.testing.assert_allclose(b.losses, a.losses, rtol=1e-4, atol=1e-7)
        torch.testing.assert_close(b.latent, a.latent, rtol=1e-4, atol=1e-5)
        if what == "latent":
            assert b.model is model
        else:
            assert b.model is not model  # its own decoder copy
            for pa, pb in zip(a.model.decoder.parameters(), b.model.decoder.parameters()):
                torch.testing.assert_close(pb, pa, rtol=1e-4, atol=1e-5)
    if what == "latent+decoder":
        assert len({id(r.model) for r in together}) == len(shapes)
    assert all(torch.equal(state[k], v) for k, v in model.state_dict().items())  # the shipped network is untouched
    assert all(p.grad is None for p in model.parameters())


def test_refine_many_refuses_latents_that_are_not_one_per_shape():
    model = _small_model()
    with pytest.raises(ValueError, match=r"latents must be \[2, 32\]"):
        refine_many(model, torch.rand(2, 300, 3), RefineConfig(steps=1), latents=torch.zeros(3, 32), progress=False)


@pytest.mark.parametrize("bad, message", [(np.zeros((10, 2)), r"\[N, 3\]"), (np.full((10, 3), np.nan), "NaN or Inf")])
def test_bad_target_points_are_refused_with_their_shape_or_problem(bad, message):
    cfg = preset("laptop").replace(n_patches=2, latent_dim=16, decoder_widths=(16,), encoder_widths=(8, 16))
    with pytest.raises(ValueError, match=message):
        refine(build_model(cfg), bad, RefineConfig(steps=1), progress=False)


def test_a_single_view_network_needs_a_starting_latent():
    cfg = preset("laptop").replace(encoder="resnet18", n_patches=2, latent_dim=16, decoder_widths=(16,), resnet_width=8)
    with pytest.raises(ValueError, match="latent=model.encoder"):
        refine(build_model(cfg), np.random.rand(50, 3), RefineConfig(steps=1), progress=False)


@pytest.mark.checkout
def test_reconstruct_refine_prints_the_held_out_chamfer_before_and_after_and_leaves_the_checkpoint(tmp_path):
    import json
    import subprocess
    import sys

    import trimesh

    trimesh.creation.box(extents=[1, 0.6, 0.4]).export(tmp_path / "box.obj")
    digest = hashlib.sha256(open(CHECKPOINT, "rb").read()).hexdigest()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "atlasnet_lib",
            "reconstruct",
            "--checkpoint",
            CHECKPOINT,
            "--input",
            str(tmp_path / "box.obj"),
            "--out",
            str(tmp_path / "box.ply"),
            "--points",
            "2500",
            "--refine",
            "40",
            "--refine-decoder",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    printed = json.loads(proc.stdout)
    report = printed["refinement"]
    assert report["what"] == "latent+decoder" and report["steps"] == 40
    assert printed["measured_on"] == "2500 held-out input points"
    assert report["chamfer_x1e3_after"] < report["chamfer_x1e3_before"]
    assert "refinement (latent+decoder, 40 steps" in proc.stderr and " -> " in proc.stderr
    assert (tmp_path / "box.ply").is_file()
    assert hashlib.sha256(open(CHECKPOINT, "rb").read()).hexdigest() == digest


def test_refine_decoder_without_refine_is_a_usage_error(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "atlasnet_lib",
            "reconstruct",
            "--checkpoint",
            CHECKPOINT,
            "--input",
            "nothing.obj",
            "--out",
            str(tmp_path / "x.ply"),
            "--refine-decoder",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2 and "--refine-decoder goes with --refine N" in proc.stderr
