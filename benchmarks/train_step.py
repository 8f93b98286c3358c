"""One Adam training step at the paper's sizes: ours (float32, and bfloat16 autocast where the CPU computes bf16
natively) against the official structure, and each against the matmul FLOP floor of its precision.

    python benchmarks/train_step.py [--preset official|paper|laptop] [--batch 32] [--small] [--force-bf16]

Sizes: B=32 shapes, K=25 patches, N=2500 generated (and input) points, latent 1024; the `official` preset's
decoder, 1024-512-512-512-3 (`--preset paper` times the paper's concat decoder instead). ``--small`` shrinks
everything (B=4, K=4, N=64, latent 64, narrow widths, 512^2 GEMMs for the rates) for a sanity run: its times
mean nothing.

What is timed (median of a few steps, each: forward, loss, zero_grad, backward, Adam step; float32 parameters and
Adam state in every variant):

- ``seconds_ours_fp32``: our model (atlasnet_lib.models) and our exact Chamfer (atlasnet_lib.losses.chamfer_distance),
  all float32, with the trainer's fused Adam (the reference keeps the official per-tensor Adam).
- ``seconds_ours_bf16``: the same, but the model forward (encoder + decoder) runs under
  ``torch.autocast("cpu", dtype=torch.bfloat16)``, so its matmuls -- and their backward -- run in bfloat16; the
  generated points are cast back with ``.float()`` and the Chamfer loss and its backward are the exact float32 ones.
  Only where the CPU multiplies bf16 natively (AVX-512 BF16 or AMX: ``atlasnet_lib.precision.native_bf16``),
  or with ``--force-bf16`` (below).
- ``seconds_reference``: the official code's structure in float32 -- Conv1d PointNet, one Conv1d decoder module per
  patch called in a Python loop with one template draw shared by the batch, concatenated -- with the official
  *Python* Chamfer (``chamfer_python.distChamfer`` of AtlasNet's ChamferDistancePytorch, reproduced in
  :func:`official_dist_chamfer`): inputs cast to float64, the full B x N x M distance matrix, four ``min`` passes
  over it, the minima cast back to float32; loss ``mean(dist1) + mean(dist2)`` as the official trainer. (At the
  full sizes that matrix is 1.6 GB in float64, and forward and backward hold a few such temporaries at once:
  budget about 5 GB, an estimate, not measured.)

Speed-ups: ``speedup_vs_reference_fp32`` = reference / ours fp32, on every CPU; ``speedup_vs_reference`` =
reference / ours bf16 (the issue's bar, >= 5), only where bf16 is native.

Floors: ``step_matmul_gflop`` counts the step's matmul FLOPs (forward, and backward for weights and for every input
that needs a gradient; the Chamfer, batch norm, activations and Adam are not counted). ``seconds_floor_fp32`` divides
it by ``gemm_gflops_fp32``, the rate of a 4096^2 float32 matmul measured in the same run; ``seconds_floor_bf16`` by
``gemm_gflops_bf16``, the rate of the same matmul in bfloat16. ``flop_floor_ratio_fp32`` / ``_bf16`` = our step of
that precision / its floor (1 = every counted FLOP at the GEMM rate and everything else free).

bf16 on a CPU without native bf16: PyTorch emulates it, several times slower than float32, and an emulated figure
is no result, so there the bf16 keys (``seconds_ours_bf16``, ``speedup_vs_reference``, ``gemm_gflops_bf16``,
``seconds_floor_bf16``, ``flop_floor_ratio_bf16``) are left out and ``bf16_skipped`` says why. ``--force-bf16``
times the emulated bf16 anyway, labelled ``"bf16_emulated": true`` (``false`` where bf16 is native);
``native_bf16`` is always printed.

Last line: one JSON object with these numbers, the sizes and the thread count.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import median_seconds  # noqa: E402

from atlasnet_lib import precision  # noqa: E402
from atlasnet_lib.config import preset  # noqa: E402
from atlasnet_lib.losses import chamfer_distance  # noqa: E402
from atlasnet_lib.models import build_model  # noqa: E402


class OfficialPatch(nn.Module):
    """Mapping2Dto3D of the official master: Conv1d MLP, latent added after the first layer."""

    def __init__(self, latent: int, widths: tuple[int, ...], concat: bool, out_tanh: bool, d: int = 2):
        super().__init__()
        first_in = d + latent if concat else d
        dims = (first_in, *widths, 3)
        self.convs = nn.ModuleList(nn.Conv1d(a, b, 1) for a, b in zip(dims[:-1], dims[1:]))
        self.bns = nn.ModuleList(nn.BatchNorm1d(w) for w in widths)
        self.concat, self.out_tanh = concat, out_tanh

    def forward(self, x, latent):  # x [1, d, P] shared by the batch, latent [B, L]
        if self.concat:
            x = torch.cat([x.expand(latent.shape[0], -1, -1), latent[:, :, None].expand(-1, -1, x.shape[2])], dim=1)
        for i, conv in enumerate(self.convs):
            x = conv(x)
            if i == 0 and not self.concat:
                x = x + latent[:, :, None]
            if i < len(self.convs) - 1:
                x = F.relu(self.bns[i](x))
        return torch.tanh(x) if self.out_tanh else x


class OfficialPointNet(nn.Module):
    """The official PointNet encoder: kernel-1 Conv1d layers on [B, C, N], max-pool, two Linear + BN + ReLU."""

    def __init__(self, latent: int, widths: tuple[int, ...]):
        super().__init__()
        dims = (3, *widths, latent)
        self.convs = nn.ModuleList(nn.Conv1d(a, b, 1) for a, b in zip(dims[:-1], dims[1:]))
        self.bns = nn.ModuleList(nn.BatchNorm1d(b) for b in dims[1:])
        self.fcs = nn.ModuleList(nn.Linear(latent, latent) for _ in range(2))
        self.fc_bns = nn.ModuleList(nn.BatchNorm1d(latent) for _ in range(2))

    def forward(self, points):
        x = points.transpose(1, 2)
        for i, (conv, bn) in enumerate(zip(self.convs, self.bns)):
            x = bn(conv(x))
            if i < len(self.convs) - 1:
                x = F.relu(x)
        x = x.max(dim=2).values
        for fc, bn in zip(self.fcs, self.fc_bns):
            x = F.relu(bn(fc(x)))
        return x


class OfficialAtlasNet(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        self.encoder = OfficialPointNet(cfg.latent_dim, cfg.encoder_widths)
        self.patches = nn.ModuleList(
            OfficialPatch(
                cfg.latent_dim, cfg.decoder_widths, cfg.latent_injection == "concat", cfg.output_activation == "tanh"
            )
            for _ in range(cfg.n_patches)
        )

    def forward(self, points):
        latent = self.encoder(points)
        outs = [patch(torch.rand(1, 2, self.cfg.points_per_patch), latent) for patch in self.patches]
        return torch.cat(outs, dim=2).transpose(1, 2)  # [B, N, 3]


def official_dist_chamfer(a: torch.Tensor, b: torch.Tensor):
    """AtlasNet's pure-PyTorch Chamfer, ``chamfer_python.distChamfer``, statement for statement: float64, the full
    [B, N, M] matrix |x|^2 + |y|^2 - 2 x y^T, and ``torch.min`` taken separately for each of the four outputs.

    Returns (dist1 [B, N] float32: squared distance from each point of ``a`` to its nearest in ``b``; dist2 [B, M]
    the other way; idx1, idx2 int32). Kept here rather than using ``losses.chamfer_bruteforce`` because the point is
    to time the official code as written (four min passes, its expand/transpose layout, the casts).
    """
    x, y = a.double(), b.double()
    bs, num_points_x, points_dim = x.size()
    bs, num_points_y, points_dim = y.size()
    xx = torch.pow(x, 2).sum(2)
    yy = torch.pow(y, 2).sum(2)
    zz = torch.bmm(x, y.transpose(2, 1))
    rx = xx.unsqueeze(1).expand(bs, num_points_y, num_points_x)
    ry = yy.unsqueeze(1).expand(bs, num_points_x, num_points_y)
    P = rx.transpose(2, 1) + ry - 2 * zz
    return torch.min(P, 2)[0].float(), torch.min(P, 1)[0].float(), torch.min(P, 2)[1].int(), torch.min(P, 1)[1].int()


def reference_loss(out: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """The official trainer's loss: ``mean(dist1) + mean(dist2)`` of distChamfer(ground truth, reconstruction)."""
    dist1, dist2, _, _ = official_dist_chamfer(points, out)
    return torch.mean(dist1) + torch.mean(dist2)


def ours_loss(out: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    return chamfer_distance(out, points).loss.mean()


BF16_SKIPPED = (
    "no native bf16 on this CPU: neither AVX-512 BF16 nor AMX (atlasnet_lib.precision.native_bf16), so "
    "PyTorch would emulate it, several times slower than float32; --force-bf16 times the emulation "
    "anyway, labelled bf16_emulated"
)


def bf16_plan(force: bool = False) -> tuple[bool, dict]:
    """(whether to time bf16, the keys that say what was done): bf16 is timed where the CPU computes it natively;
    elsewhere only with ``force``, labelled ``bf16_emulated``, else it is skipped with the reason."""
    native = precision.native_bf16("cpu")  # looked up on the module, so a test can monkeypatch it
    if native or force:
        return True, {"native_bf16": native, "bf16_emulated": not native}
    return False, {"native_bf16": False, "bf16_skipped": BF16_SKIPPED}


def sig(value: float) -> float:
    """4 significant digits, so tiny ``--small`` times stay readable."""
    return float(f"{value:.4g}")


def matmul_flops(cfg, batch: int, n_in: int) -> float:
    """Matmul FLOPs of one training step: 2mnk forward, 2mnk for each weight gradient, 2mnk for each input
    gradient except where the input is data (encoder's first conv, decoder's template input)."""

    def mlp(dims, rows, first_input_grad):
        total = 0.0
        for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
            per = 2.0 * rows * a * b
            total += per * (3 if (i > 0 or first_input_grad) else 2)
        return total

    enc = mlp((3, *cfg.encoder_widths, cfg.latent_dim), batch * n_in, False)
    enc += mlp((cfg.latent_dim, cfg.latent_dim, cfg.latent_dim), batch, True)
    rows = batch * cfg.n_patches * cfg.points_per_patch
    dec = mlp((2, *cfg.decoder_widths, 3), rows, False)
    if cfg.latent_injection == "concat":  # W_z z once per shape and patch (what our decoder computes)
        dec += 3 * 2.0 * batch * cfg.n_patches * cfg.latent_dim * cfg.decoder_widths[0]
    return enc + dec


def gemm_rate(n: int = 4096, dtype: torch.dtype = torch.float32) -> float:
    """FLOP/s of one n x n by n x n matmul in ``dtype``, median of 5."""
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    return 2.0 * n**3 / median_seconds(lambda: a @ b, repeats=5)


def step_loss(model, points, loss_fn, bf16: bool = False) -> torch.Tensor:
    """Forward and loss of one step. With ``bf16`` only the model forward is under bfloat16 autocast; its output is
    cast back to float32 before the (float32) loss."""
    ctx = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
    with ctx:
        out = model(points)
    return loss_fn(out.float().reshape(points.shape[0], -1, 3), points)


def step_fn(model, opt, points, loss_fn, bf16: bool = False):
    def run():
        loss = step_loss(model, points, loss_fn, bf16)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss

    return run


def ours_step(cfg, points, seed: int = 0, bf16: bool = False):
    """One training step of our model as a callable: the model built from ``seed``, the trainer's fused Adam
    (as atlasnet_lib.training.train runs it), ``bf16``: the forward under bfloat16 autocast."""
    torch.manual_seed(seed)
    model = build_model(cfg)
    opt = torch.optim.Adam(model.parameters(), cfg.lr, fused=True)
    return step_fn(model, opt, points, ours_loss, bf16)


def sizes(preset_name: str, batch: int, small: bool):
    """(config, batch): the paper's sizes, or tiny ones of the same structure for a sanity run."""
    if not small:
        return preset(preset_name, n_patches=25, n_points=2500, n_input_points=2500), batch
    base = preset(preset_name)
    latent = 64
    widths = tuple(max(4, w // 16) for w in base.decoder_widths)
    if base.latent_injection == "add":
        widths = (latent, *widths[1:])
    return preset(
        preset_name,
        n_patches=4,
        n_points=64,
        n_input_points=64,
        latent_dim=latent,
        decoder_widths=widths,
        encoder_widths=(16, 32),
    ), 4


def main(
    preset_name: str = "official", batch: int = 32, seed: int = 0, small: bool = False, force_bf16: bool = False
) -> dict:
    cfg, batch = sizes(preset_name, batch, small)
    time_bf16, bf16_keys = bf16_plan(force_bf16)
    torch.manual_seed(seed)
    points = torch.rand(batch, cfg.n_input_points, 3)

    ours_fp32 = median_seconds(ours_step(cfg, points, seed), repeats=3)
    ours_bf16 = median_seconds(ours_step(cfg, points, seed, bf16=True), repeats=3) if time_bf16 else None
    torch.manual_seed(seed)
    ref_model = OfficialAtlasNet(cfg)
    ref = median_seconds(
        step_fn(ref_model, torch.optim.Adam(ref_model.parameters(), cfg.lr), points, reference_loss), repeats=2
    )
    n_gemm = 512 if small else 4096
    rate_fp32 = gemm_rate(n_gemm, torch.float32)
    flops = matmul_flops(cfg, batch, cfg.n_input_points)
    floor_fp32 = flops / rate_fp32
    result = {
        "preset": preset_name,
        "small": small,
        "batch": batch,
        "patches": cfg.n_patches,
        "points": cfg.n_points,
        "input_points": cfg.n_input_points,
        "latent": cfg.latent_dim,
        "decoder_widths": list(cfg.decoder_widths),
        **bf16_keys,
        "seconds_ours_fp32": sig(ours_fp32),
        "seconds_reference": sig(ref),
        "speedup_vs_reference_fp32": sig(ref / ours_fp32),
        "step_matmul_gflop": sig(flops / 1e9),
        "gemm_n": n_gemm,
        "gemm_gflops_fp32": sig(rate_fp32 / 1e9),
        "seconds_floor_fp32": sig(floor_fp32),
        "flop_floor_ratio_fp32": sig(ours_fp32 / floor_fp32),
        "threads": torch.get_num_threads(),
    }
    if time_bf16:
        rate_bf16 = gemm_rate(n_gemm, torch.bfloat16)
        floor_bf16 = flops / rate_bf16
        result.update(
            {
                "seconds_ours_bf16": sig(ours_bf16),
                "speedup_vs_reference": sig(ref / ours_bf16),
                "gemm_gflops_bf16": sig(rate_bf16 / 1e9),
                "seconds_floor_bf16": sig(floor_bf16),
                "flop_floor_ratio_bf16": sig(ours_bf16 / floor_bf16),
            }
        )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="official", choices=["official", "paper", "laptop"])
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--small", action="store_true", help="tiny sizes for a sanity run (times mean nothing)")
    parser.add_argument(
        "--force-bf16", action="store_true", help="time bf16 even where the CPU emulates it (labelled bf16_emulated)"
    )
    args = parser.parse_args()
    main(args.preset, args.batch, small=args.small, force_bf16=args.force_bf16)
