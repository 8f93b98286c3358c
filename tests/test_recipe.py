"""The training recipe's levers: step-length runs, lr schedules, bf16 autocast, batch-norm placement, the residual
template, the train-points cap -- and that each keeps the trainer's guarantees (exact resume, determinism)."""

import json
import warnings

import pytest
import torch
from helpers import Blobs, tiny

from atlasnet_lib.config import AtlasNetConfig, preset
from atlasnet_lib.models import PointNetEncoder, autocast, build_model, predict_points
from atlasnet_lib.training import lr_factor, train


def step_cfg(**kw):
    return tiny(**{"steps": 10, "lr_schedule": "cosine", "warmup_steps": 2, "lr_final": 0.1, **kw})


def test_a_step_scheduled_run_makes_exactly_that_many_optimiser_steps(tmp_path):
    cfg = step_cfg(steps=7)  # 12 shapes, batch 4: 3 steps per epoch, so the run stops inside its third epoch
    res = train(cfg, Blobs(12, 0), Blobs(4, 1), tmp_path, progress=False)
    assert [r["step"] for r in res.history] == [3, 6, 7]
    assert "test_chamfer" in res.history[-1]
    saved = json.loads((tmp_path / "history.json").read_text())
    assert saved[-1]["step"] == 7


def test_cosine_schedule_warms_up_then_decays_to_the_final_fraction():
    cfg = step_cfg(steps=100, warmup_steps=10, lr_final=0.01)
    f = [lr_factor(cfg, s, 5, 100) for s in range(100)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(f[9:], f[10:]))  # monotone after the warm-up
    assert f[-1] == pytest.approx(0.01)
    short = step_cfg(steps=20, warmup_steps=100)  # the warm-up is capped at a fifth of the run
    assert [lr_factor(short, s, 5, 20) for s in range(4)] == pytest.approx([0.25, 0.5, 0.75, 1.0])


def test_multistep_factor_matches_torch_multisteplr_per_epoch():
    cfg = tiny(lr_steps=(2, 5))
    opt = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=1.0)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, [2, 5], 0.1)
    for epoch in range(8):
        for s in range(3):
            assert lr_factor(cfg, epoch * 3 + s, 3, 24) == pytest.approx(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()


def test_asking_for_epochs_or_lr_steps_switches_a_step_preset_to_that_schedule():
    base = preset("laptop")
    assert base.steps > 0 and base.lr_schedule == "cosine"
    by_epochs = preset("laptop", epochs=20, lr_steps=(15,))
    assert by_epochs.steps == 0 and by_epochs.lr_schedule == "multistep"
    both = preset("laptop", epochs=20, steps=50)
    assert both.steps == 50
    # a saved config (every field present) comes back unchanged
    assert AtlasNetConfig.from_dict(base.to_dict()) == base


def test_step_scheduled_bf16_run_resumes_exactly(tmp_path):
    cfg = step_cfg(steps=9, precision="bf16")
    full = train(cfg, Blobs(12, 0), None, tmp_path / "full", progress=False)
    train(cfg, Blobs(12, 0), None, tmp_path / "part", progress=False, stop_after_epochs=1)
    resumed = train(cfg, Blobs(12, 0), None, tmp_path / "part", progress=False)
    assert [r["train_chamfer"] for r in resumed.history] == [r["train_chamfer"] for r in full.history]
    for a, b in zip(full.model.state_dict().values(), resumed.model.state_dict().values()):
        assert torch.equal(a, b)


def test_bf16_autocast_gives_float32_points_close_to_float32():
    cfg32 = tiny(precision="fp32")
    model = build_model(cfg32).eval()
    x = Blobs(4, 0)[0]["points"][None].repeat(2, 1, 1)
    grid = model.template_grid(100)[0]
    samples = torch.from_numpy(grid).expand(2, -1, -1, -1)
    ref = model(x, samples=samples)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # where bf16 is emulated, forcing it warns
        with autocast("bf16", torch.device("cpu")):
            low = model(x, samples=samples)
    assert low.dtype == torch.float32  # the output layer runs in float32 under autocast
    assert (low - ref).abs().max() < 0.05 * ref.abs().max()


def test_encoder_without_batch_norm_has_no_batch_norm_layers():
    enc = PointNetEncoder(32, (16, 32), batch_norm=False)
    assert not any(isinstance(m, torch.nn.BatchNorm1d) for m in enc.modules())
    model = build_model(tiny(encoder_batch_norm=False, batch_norm=False))
    assert not any(isinstance(m, torch.nn.BatchNorm1d) for m in model.modules())
    # the outputs of one shape do not depend on the others in the batch (no batch statistics anywhere)
    model.train()
    x = torch.rand(3, 100, 3)
    s = model.template_samples(3, 100, generator=torch.Generator().manual_seed(0))
    alone = model(x[:1], samples=s[:1])
    assert torch.allclose(model(x, samples=s)[:1], alone, atol=1e-6)


def test_residual_template_decoder_starts_from_the_template():
    cfg = tiny(template="sphere", n_patches=1, template_residual=True)
    model = build_model(cfg).eval()
    for w, b in zip(model.decoder.weights[-1:], model.decoder.biases[-1:]):
        torch.nn.init.zeros_(w), torch.nn.init.zeros_(b)
    grid = torch.from_numpy(model.template_grid(200)[0])[None]
    out = model(torch.rand(1, 100, 3), samples=grid)
    assert torch.equal(out, grid)
    with pytest.raises(ValueError, match="template_residual"):
        tiny(template_residual=True)  # square patches are 2-D


def test_train_points_caps_input_target_and_generated_points(tmp_path, monkeypatch):
    import atlasnet_lib.training as T

    seen = []
    real = T.chamfer_distance

    def spy(x, y, *a, **k):
        seen.append((x.shape[1], y.shape[1]))
        return real(x, y, *a, **k)

    monkeypatch.setattr(T, "chamfer_distance", spy)
    train(step_cfg(steps=2, train_points=60), Blobs(8, 0, n_points=200), None, progress=False)
    assert seen == [(60, 60), (60, 60)]


def test_predict_points_under_autocast_is_deterministic():
    cfg = tiny(precision="bf16")
    model = build_model(cfg).eval()
    x = torch.rand(2, 100, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # where bf16 is emulated, forcing it warns
        with autocast("bf16", torch.device("cpu")):
            a = predict_points(model, x, regular=True)
            b = predict_points(model, x, regular=True)
    assert torch.equal(a, b)


def test_first_items_is_a_prefix_that_forwards_set_epoch_and_bounds_its_index():
    from atlasnet_lib.data import FirstItems

    base = Blobs(6, 0)
    first = FirstItems(base, 4)
    assert len(first) == 4 and len(FirstItems(base, 100)) == 6
    first.set_epoch(3)
    assert base.epoch == 3
    assert torch.equal(first[2]["points"], base[2]["points"])
    with pytest.raises(IndexError, match="first 4"):
        first[4]


def test_plot_history_draws_loss_train_and_test_against_steps(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from atlasnet_lib.training import plot_history

    res = train(step_cfg(steps=6), Blobs(8, 0), Blobs(4, 1), progress=False, eval_every=1, eval_train_set=Blobs(4, 0))
    ax = plot_history(res.history)
    assert ax.get_xlabel() == "optimiser step"
    assert [line.get_label() for line in ax.get_lines()] == [
        "training loss (random samples)",
        "train shapes (regular grid)",
        "test (regular grid)",
    ]
    assert list(ax.get_lines()[2].get_xdata()) == [r["step"] for r in res.history]
