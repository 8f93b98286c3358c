"""Meshing a learned atlas: a 122,500-vertex grid mesh (section 4.3), then ray shooting + PSR on it.

    python benchmarks/meshing.py

Model: the ``laptop`` preset with 25 patches, *randomly initialised*: neither the time nor the memory of a forward
pass depends on the weights' values (PSR time does depend a little on the shape), so the benchmark needs no trained
checkpoint. The input is one random 2500-point cloud on a sphere.

Last line: JSON with seconds_122500 (goal <= 2 s), extra_mb_122500 (goal <= 500 MB, peak in a fresh process) and
the seconds of ray shooting 100k points and of screened PSR (depth 8) on that mesh.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _measure import median_seconds, peak_extra_mb_fresh  # noqa: E402

from atlasnet_lib.config import preset  # noqa: E402
from atlasnet_lib.models import AtlasNet  # noqa: E402
from atlasnet_lib.poisson import poisson_reconstruct, ray_shot_points  # noqa: E402

N_VERTICES = 122_500  # 25 patches x 70 x 70: the paper's "very high resolution" regime
N_PATCHES = 25


def encoded_model(seed: int = 0):
    """(model in eval mode, latent [1, L]) for one random sphere cloud; random weights (see the module docstring)."""
    torch.manual_seed(seed)
    cfg = preset("laptop", n_patches=N_PATCHES)
    model = AtlasNet(cfg).eval()
    g = torch.randn(1, cfg.n_input_points, 3, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        latent = model.encoder(g / g.norm(dim=-1, keepdim=True))
    return model, latent


def mesh_122500(inputs):
    model, latent = inputs
    return model.generate_mesh(latent, N_VERTICES)


def main(seed: int = 0) -> dict:
    print("model: laptop preset, 25 patches, RANDOM INIT (no trained checkpoint exists yet)")
    inputs = encoded_model(seed)
    mesh = mesh_122500(inputs)
    V, F = mesh.vertices, mesh.faces
    seconds = median_seconds(lambda: mesh_122500(inputs), repeats=5)
    # Fresh process: the first call's peak, with no earlier call having grown the heap.
    extra = peak_extra_mb_fresh(encoded_model, mesh_122500)
    print(f"grid mesh: {len(V)} vertices, {len(F)} faces, {seconds:.3f} s, peak +{extra:.0f} MB")

    timer = {}
    shot = {}

    def shoot():
        shot["pn"] = ray_shot_points(V, F, n_points=100_000, seed=seed)

    timer["ray"] = median_seconds(shoot, repeats=3)
    points, normals = shot["pn"]
    out = {}

    def psr():
        out["VF"] = poisson_reconstruct(points, normals, depth=8)

    timer["psr"] = median_seconds(psr, repeats=1, warmup=0)
    Vp, Fp = out["VF"]
    print(
        f"ray shooting: {len(points)} points in {timer['ray']:.3f} s; PSR depth 8: {len(Vp)} vertices, "
        f"{len(Fp)} faces in {timer['psr']:.2f} s"
    )
    result = {
        "seconds_122500": round(seconds, 3),
        "goal_seconds_122500": 2.0,
        "extra_mb_122500": round(extra, 1),
        "goal_extra_mb_122500": 500,
        "seconds_ray_shot_100k": round(timer["ray"], 3),
        "seconds_psr_depth8": round(timer["psr"], 2),
        "n_vertices": int(len(V)),
        "n_faces": int(len(F)),
        "psr_vertices": int(len(Vp)),
        "weights": "random init (no trained checkpoint yet)",
        "threads": torch.get_num_threads(),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
