"""Chamfer distance: ours (k-d tree + gather) against the official brute force, forward + backward.

    python benchmarks/chamfer.py

Last line: JSON with speedup_b32_n2500 (goal >= 25), seconds_b1_n30000 (goal <= 0.15), extra_mb_b1_n30000
(goal <= 150). The brute force runs as the official code runs it: float32 inputs, the full B x N x M matrix.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import median_seconds, peak_extra_mb_fresh  # noqa: E402

from atlasnet_lib.losses import chamfer_bruteforce, chamfer_distance  # noqa: E402


def fwd_bwd(fn, x, y):
    def run():
        xg = x.detach().requires_grad_(True)
        yg = y.detach().requires_grad_(True)
        fn(xg, yg).loss.mean().backward()

    return run


def clouds_30000(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(1, 30_000, 3, generator=g), torch.rand(1, 30_000, 3, generator=g)


def run_once(xy) -> None:
    fwd_bwd(chamfer_distance, *xy)()


def main(seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(32, 2500, 3, generator=g)
    y = torch.rand(32, 2500, 3, generator=g)
    ours = median_seconds(fwd_bwd(chamfer_distance, x, y), repeats=7)
    brute = median_seconds(fwd_bwd(lambda a, b: chamfer_bruteforce(a, b, dtype=None), x, y), repeats=2)
    big = median_seconds(fwd_bwd(chamfer_distance, *clouds_30000(seed)), repeats=7)
    # In a fresh process: the first call's peak, with nothing earlier having grown the heap.
    extra = peak_extra_mb_fresh(clouds_30000, run_once)
    result = {
        "seconds_b32_n2500_ours": round(ours, 4),
        "seconds_b32_n2500_bruteforce_float32": round(brute, 3),
        "speedup_b32_n2500": round(brute / ours, 1),
        "seconds_b1_n30000": round(big, 4),
        "extra_mb_b1_n30000": round(extra, 1),
        "threads": torch.get_num_threads(),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
