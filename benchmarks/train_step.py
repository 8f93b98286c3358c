"""One Adam training step at the paper's sizes: ours against the official structure and the matmul FLOP floor.

    python benchmarks/train_step.py [--preset official|paper|laptop]

Sizes: B=32 shapes, K=25 patches, N=2500 generated (and input) points, latent 1024, hidden 512 (the `official`
preset's decoder, 1024-512-512-512-3; `--preset paper` times the paper's concat decoder instead).
Reference: the official code's structure -- PointNet, then one Conv1d decoder module per patch called in a Python
loop with one template draw shared by the batch, concatenated, then the brute-force float32 Chamfer.
Floor: the step's matmul FLOPs (forward, and backward for weights and for every input that needs a gradient) at
the GEMM rate of a 4096^3 float32 matmul measured in the same run.

Last line: JSON with speedup_vs_reference (goal >= 5) and flop_floor_ratio (goal <= 2).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import median_seconds  # noqa: E402

from atlasnet_lib.config import preset  # noqa: E402
from atlasnet_lib.losses import chamfer_bruteforce, chamfer_distance  # noqa: E402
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
            x = torch.cat([x.expand(latent.shape[0], -1, -1),
                           latent[:, :, None].expand(-1, -1, x.shape[2])], dim=1)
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
            OfficialPatch(cfg.latent_dim, cfg.decoder_widths, cfg.latent_injection == "concat",
                          cfg.output_activation == "tanh") for _ in range(cfg.n_patches))

    def forward(self, points):
        latent = self.encoder(points)
        outs = [patch(torch.rand(1, 2, self.cfg.points_per_patch), latent) for patch in self.patches]
        return torch.cat(outs, dim=2).transpose(1, 2)  # [B, N, 3]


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


def gemm_rate(n: int = 4096) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    return 2.0 * n ** 3 / median_seconds(lambda: a @ b, repeats=5)


def step_fn(model, opt, points, chamfer):
    def run():
        out = model(points).reshape(points.shape[0], -1, 3)
        loss = chamfer(out, points).loss.mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return run


def main(preset_name: str = "official", batch: int = 32, seed: int = 0) -> dict:
    cfg = preset(preset_name, n_patches=25, n_points=2500)
    torch.manual_seed(seed)
    points = torch.rand(batch, cfg.n_input_points, 3)
    ours_model = build_model(cfg)
    ours = median_seconds(step_fn(ours_model, torch.optim.Adam(ours_model.parameters(), cfg.lr), points,
                                  chamfer_distance), repeats=3)
    ref_model = OfficialAtlasNet(cfg)
    ref = median_seconds(step_fn(ref_model, torch.optim.Adam(ref_model.parameters(), cfg.lr), points,
                                 lambda a, b: chamfer_bruteforce(a, b, dtype=None)), repeats=2)
    rate = gemm_rate()
    flops = matmul_flops(cfg, batch, cfg.n_input_points)
    floor = flops / rate
    result = {
        "preset": preset_name, "batch": batch, "patches": cfg.n_patches, "points": cfg.n_points,
        "latent": cfg.latent_dim, "decoder_widths": list(cfg.decoder_widths),
        "seconds_ours": round(ours, 3), "seconds_reference": round(ref, 3),
        "gemm_gflops": round(rate / 1e9, 1), "step_matmul_gflop": round(flops / 1e9, 1),
        "seconds_floor": round(floor, 3), "speedup_vs_reference": round(ref / ours, 2),
        "flop_floor_ratio": round(ours / floor, 2), "threads": torch.get_num_threads(),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="official", choices=["official", "paper", "laptop"])
    parser.add_argument("--batch", type=int, default=32)
    args = parser.parse_args()
    main(args.preset, args.batch)
