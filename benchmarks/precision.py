"""bfloat16 against float32 on this CPU, side by side: what ``precision="auto"`` (atlasnet_lib.precision) picks
here, and what each precision costs in the three places the networks run it.

    python benchmarks/precision.py [--repeats 3] [--small] [--force-bf16]

Timed, in one run, bf16 and float32 in turns (each gets one warm-up call, then repeat i runs bf16 first and repeat
i+1 float32 first, so the machine's load hits both alike); every figure is the median of ``--repeats`` calls:

- ``train_step``: one Adam step of our model at the paper's sizes with the ``official`` preset's decoder (B=32,
  K=25, N=2500, latent 1024), built by ``benchmarks/train_step.py`` (``ours_step``): forward, Chamfer, backward,
  fused Adam; bf16 runs the forward under bf16 autocast, the loss and the parameters stay float32.
- ``reconstruct``: ``an.reconstruct(ae_25patches, MESH, refine=100, refine_decoder=True, precision=...)`` on a
  test-split CC0 mesh (the office chair): reading and sampling the mesh, encoding, 100 refinement steps of the code
  and a decoder copy, decoding the 22,500-vertex output. Only the refinement runs at the precision asked for.
- ``orientation``: ``atlasnet_lib.orientation.search_orientation`` (what ``reconstruct(up="auto")`` runs first) on
  that mesh's 2,500 input points with its defaults, with ``model.precision`` set to the precision timed.

Keys of the printed JSON object (its last line):

- ``auto_picks``: ``resolve("auto")`` here, "bf16" or "fp32"; ``native_bf16``: ``native_bf16("cpu")``, whether
  the CPU multiplies bf16 natively; ``avx512_bf16``, ``amx``: the two instruction sets that make it so;
  ``threads``: torch's thread count; ``small``, ``repeats``: how the run was made.
- ``gemm_n``, ``gemm_gflops_fp32``: the rate of one ``gemm_n``-square float32 matmul (4096; train_step.py's
  ``gemm_rate``, median of 5); ``gemm_gflops_bf16``: the same in bf16.
- ``seconds_<task>_fp32``, ``seconds_<task>_bf16`` for ``<task>`` = ``train_step``, ``reconstruct``,
  ``orientation``, and ``bf16_over_fp32_<task>``: bf16's seconds over float32's (below 1: bf16 is faster).
- ``mesh``, ``checkpoint``: what ``reconstruct`` and ``orientation`` ran on.

The rule: an emulated bf16 figure is never printed as a result. Where ``native_bf16`` is false, PyTorch emulates
bf16 (several times slower than float32), so only float32 is timed: every bf16 key (``gemm_gflops_bf16``,
``seconds_*_bf16``, ``bf16_over_fp32_*``) is left out and ``bf16_skipped`` gives the reason. ``--force-bf16``
times the emulation anyway, and the output says ``"bf16_emulated": true`` (``false`` whenever bf16 is timed
natively).

``--small``: tiny sizes for a smoke test of a few seconds (train_step.py's ``--small`` sizes, 512^2 GEMMs, 2
refinement steps and a 2,500-vertex output, a 2-step search of 2 candidates on 500 points, 1 repeat): its times
mean nothing.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train_step  # noqa: E402
from _measure import median_seconds  # noqa: E402

import atlasnet_lib as an  # noqa: E402
from atlasnet_lib import precision  # noqa: E402
from atlasnet_lib.data import data_root  # noqa: E402
from atlasnet_lib.inputs import read_input  # noqa: E402
from atlasnet_lib.orientation import search_orientation  # noqa: E402

CHECKPOINT = "ae_25patches"
MESH = "chair/quaternius_furniture2019-officechair.glb"  # in the objects' test split
SIZES = {  # full, small
    "gemm_n": (4096, 512),
    "refine": (100, 2),
    "n_points": (22_500, 2500),  # output vertices of reconstruct (its default)
    "search": ({}, {"steps": 2, "keep": 2, "n_points": 200}),  # search_orientation's keywords (full: its defaults)
    "search_input": (None, 500),  # points given to the search (None: the encoder's n_input_points)
}


def interleaved(fns: dict, repeats: int) -> dict[str, float]:
    """Median seconds of each of ``fns`` (name -> callable): one warm-up call each, then ``repeats`` rounds that
    time each once, the order reversed every other round."""
    names = list(fns)
    for name in names:
        fns[name]()
    times = {name: [] for name in names}
    for i in range(repeats):
        for name in names if i % 2 == 0 else names[::-1]:
            times[name].append(median_seconds(fns[name], repeats=1, warmup=0))
    return {name: statistics.median(t) for name, t in times.items()}


def train_step_fns(small: bool, seed: int = 0) -> dict:
    cfg, batch = train_step.sizes("official", 32, small)
    torch.manual_seed(seed)
    points = torch.rand(batch, cfg.n_input_points, 3)
    return {p: train_step.ours_step(cfg, points, seed, bf16=p == "bf16") for p in ("fp32", "bf16")}


def reconstruct_fns(model, mesh: Path, small: bool) -> dict:
    refine, n_points = SIZES["refine"][small], SIZES["n_points"][small]
    return {
        p: (lambda p=p: an.reconstruct(model, mesh, refine=refine, refine_decoder=True, n_points=n_points, precision=p))
        for p in ("fp32", "bf16")
    }


def orientation_fns(model, mesh: Path, small: bool) -> dict:
    n_input = SIZES["search_input"][small] or model.cfg.n_input_points
    points = read_input(mesh, "points", n_input, seed=0).tensor[0].cpu().numpy()

    def run(p: str):
        model.precision = p
        return search_orientation(model, points, seed=0, progress=False, **SIZES["search"][small])

    return {p: (lambda p=p: run(p)) for p in ("fp32", "bf16")}


def main(small: bool = False, repeats: int | None = None, force_bf16: bool = False) -> dict:
    repeats = repeats or (1 if small else 3)
    time_bf16, bf16_keys = train_step.bf16_plan(force_bf16)
    timed = ("bf16", "fp32") if time_bf16 else ("fp32",)
    sig = train_step.sig
    result = {
        "auto_picks": precision.resolve("auto", "cpu"),
        "native_bf16": bf16_keys["native_bf16"],
        "avx512_bf16": bool(torch.cpu._is_avx512_bf16_supported()),
        "amx": bool(torch.cpu._is_amx_tile_supported()),
        "threads": torch.get_num_threads(),
        "small": small,
        "repeats": repeats,
        **{k: v for k, v in bf16_keys.items() if k != "native_bf16"},
    }
    n_gemm = SIZES["gemm_n"][small]
    result["gemm_n"] = n_gemm
    result["gemm_gflops_fp32"] = sig(train_step.gemm_rate(n_gemm, torch.float32) / 1e9)
    if time_bf16:
        result["gemm_gflops_bf16"] = sig(train_step.gemm_rate(n_gemm, torch.bfloat16) / 1e9)

    model = an.pretrained(CHECKPOINT)
    mesh = data_root() / MESH
    result["checkpoint"], result["mesh"] = CHECKPOINT, MESH
    tasks = {
        "train_step": lambda: train_step_fns(small),
        "reconstruct": lambda: reconstruct_fns(model, mesh, small),
        "orientation": lambda: orientation_fns(model, mesh, small),
    }
    for task, build in tasks.items():
        fns = build()
        seconds = interleaved({p: fns[p] for p in timed}, repeats)
        del fns  # the training step's two models and their Adam state
        for p in ("fp32", "bf16"):
            if p in seconds:
                result[f"seconds_{task}_{p}"] = sig(seconds[p])
        if time_bf16:
            result[f"bf16_over_fp32_{task}"] = sig(seconds["bf16"] / seconds["fp32"])
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=None, help="timed calls per precision (default 3, 1 --small)")
    parser.add_argument("--small", action="store_true", help="tiny sizes for a smoke test (times mean nothing)")
    parser.add_argument(
        "--force-bf16", action="store_true", help="time bf16 even where the CPU emulates it (labelled bf16_emulated)"
    )
    args = parser.parse_args()
    main(args.small, args.repeats, args.force_bf16)
