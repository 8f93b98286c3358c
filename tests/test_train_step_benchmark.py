"""benchmarks/train_step.py at tiny sizes: its reference Chamfer is the exact Chamfer, its bfloat16 step computes
about the same loss as the float32 one, and the script prints every number the README's Benchmarks table uses --
its bf16 figures only where the CPU computes bf16 natively (or --force-bf16 asks, labelled as emulated)."""

import json

import pytest
import torch
from helpers import load_benchmark

from atlasnet_lib.losses import chamfer_distance

pytestmark = pytest.mark.checkout


@pytest.fixture(scope="module")
def ts():
    return load_benchmark("train_step")


def _shapes(batch, n, seed):
    """Random clouds that differ from shape to shape (scale and offset), as real shapes do: batch norm over
    i.i.d. uniform clouds divides by a near-zero between-shape spread and amplifies any rounding."""
    g = torch.Generator().manual_seed(seed)
    pts = torch.rand(batch, n, 3, generator=g) - 0.5
    return pts * (0.2 + torch.rand(batch, 1, 3, generator=g)) + 0.2 * torch.randn(batch, 1, 3, generator=g)


@pytest.mark.parametrize("n, m", [(50, 50), (37, 64)])
def test_official_python_chamfer_equals_ours(ts, n, m):
    torch.manual_seed(0)
    x = torch.rand(3, n, 3, requires_grad=True)
    y = torch.rand(3, m, 3, requires_grad=True)
    dist1, dist2, idx1, idx2 = ts.official_dist_chamfer(x, y)
    ours = chamfer_distance(x, y)
    assert dist1.dtype == torch.float32 and idx1.dtype == torch.int32
    torch.testing.assert_close(dist1.mean(1) + dist2.mean(1), ours.loss, rtol=1e-5, atol=0)
    torch.testing.assert_close(dist1, ours.dist_xy, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(dist2, ours.dist_yx, rtol=1e-5, atol=1e-7)
    assert torch.equal(idx1.long(), ours.idx_xy) and torch.equal(idx2.long(), ours.idx_yx)
    # The training losses agree too (official trainer: distChamfer(ground truth, reconstruction)).
    ref_loss, our_loss = ts.reference_loss(x, y), ts.ours_loss(x, y)
    torch.testing.assert_close(ref_loss, our_loss, rtol=1e-5, atol=0)
    # ... and so do their gradients (only each nearest pair contributes, in both).
    ref_grads = torch.autograd.grad(ref_loss, (x, y))
    our_grads = torch.autograd.grad(our_loss, (x, y))
    for a, b in zip(ref_grads, our_grads):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("preset_name", ["official", "paper"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bf16_step_loss_close_to_fp32(ts, preset_name, seed):
    cfg, batch = ts.sizes(preset_name, 32, small=True)
    torch.manual_seed(seed)
    model = ts.build_model(cfg)
    points = _shapes(batch, cfg.n_input_points, seed)
    torch.manual_seed(100 + seed)  # the same template draw for both
    loss32 = ts.step_loss(model, points, ts.ours_loss)
    torch.manual_seed(100 + seed)
    loss16 = ts.step_loss(model, points, ts.ours_loss, bf16=True)
    assert loss16.dtype == torch.float32  # the loss itself is float32
    # Loose: bfloat16 keeps 8 mantissa bits and the tiny model's batch norm runs over 4 shapes; 1-5% is typical.
    assert abs(loss16.item() / loss32.item() - 1) < 0.1, (loss32.item(), loss16.item())
    # One full bf16 step leaves float32, finite parameters.
    opt = torch.optim.Adam(model.parameters(), cfg.lr)
    ts.step_fn(model, opt, points, ts.ours_loss, bf16=True)()
    assert all(p.dtype == torch.float32 and torch.isfinite(p).all() for p in model.parameters())


FP32_KEYS = (
    "seconds_ours_fp32",
    "seconds_reference",
    "speedup_vs_reference_fp32",
    "gemm_gflops_fp32",
    "seconds_floor_fp32",
    "flop_floor_ratio_fp32",
    "threads",
)
BF16_KEYS = (
    "seconds_ours_bf16",
    "speedup_vs_reference",
    "gemm_gflops_bf16",
    "seconds_floor_bf16",
    "flop_floor_ratio_bf16",
)


def _printed(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_script_small_prints_every_number(ts, capsys):
    result = ts.main(small=True)
    printed = _printed(capsys)
    assert printed == result
    native = ts.precision.native_bf16("cpu")
    assert result["native_bf16"] is native
    # bf16 is timed only where the CPU computes it natively; elsewhere its keys are left out, with the reason
    for key in FP32_KEYS + (BF16_KEYS if native else ()):
        assert result[key] > 0, key
    assert (result["batch"], result["patches"], result["points"]) == (4, 4, 64)
    if native:
        assert result["bf16_emulated"] is False and "bf16_skipped" not in result
        assert result["speedup_vs_reference"] == pytest.approx(
            result["seconds_reference"] / result["seconds_ours_bf16"], rel=1e-2
        )
    else:
        assert not set(BF16_KEYS) & set(result) and result["bf16_skipped"].startswith("no native bf16")


def test_no_bf16_figures_without_native_bf16(ts, capsys, monkeypatch):
    """On a CPU that would emulate bf16 no bf16 figure is printed, unless --force-bf16 asks, and then it is labelled."""
    monkeypatch.setattr(ts.precision, "native_bf16", lambda device="cpu": False)
    result = ts.main(small=True)
    printed = _printed(capsys)
    assert printed == result
    assert {k for k in printed if "bf16" in k} == {"native_bf16", "bf16_skipped"}
    assert printed["native_bf16"] is False and printed["bf16_skipped"].startswith("no native bf16 on this CPU: ")
    assert "speedup_vs_reference" not in printed
    for key in FP32_KEYS:
        assert printed[key] > 0, key

    forced = ts.main(small=True, force_bf16=True)
    assert _printed(capsys) == forced
    assert forced["bf16_emulated"] is True and "bf16_skipped" not in forced
    for key in FP32_KEYS + BF16_KEYS:
        assert forced[key] > 0, key
