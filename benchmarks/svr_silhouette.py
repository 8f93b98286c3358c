"""Single view with test-time refinement to the input's silhouette (``refine.refine_to_silhouette``).

    python benchmarks/svr_silhouette.py [--steps 100] [--lr 0.01] [--networks NAME_OR_FILE,...] [--out FILE]

The committed JSON also holds three runs of svr_25patches' command from the recipe study, seeds 0-2 on another CPU
model (``benchmarks/recipe.py``'s exp_svr_mixed16_amd*; their checkpoints are not committed, EXPERIMENTS has their
commands):

    python benchmarks/svr_silhouette.py --networks svr_25patches,svr_points,runs/exp_svr_mixed16_amd/checkpoint.pt,\
        runs/exp_svr_mixed16_amd_seed1/checkpoint.pt,runs/exp_svr_mixed16_amd_seed2/checkpoint.pt \
        --out benchmarks/svr_silhouette.json

For every test shape of the CC0 objects (the 26 renders ``evaluate`` measures: view 0 of each), both single-view
checkpoints' codes are refined for ``--steps`` Adam steps so that the decoded surface, seen through the render's
camera (``rendering_metadata.txt``), covers the render's alpha mask and stays inside it. The test Chamfer (x10^3,
regular grid, 2,500 points, the ground-truth points the checkpoint's record was measured on) is printed before and
after, per shape and on average, with the CPU seconds. The settings are the point refinement's (lr 0.01, 2,500
generated points a step) with notebook 01's 100 steps, chosen before looking at any test figure.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from atlasnet_lib.api import load  # noqa: E402
from atlasnet_lib.data import ShapeNetDataset, formats  # noqa: E402
from atlasnet_lib.losses import chamfer_distance  # noqa: E402
from atlasnet_lib.paper.notebook import LAPTOP_DIR  # noqa: E402
from atlasnet_lib.refine import RefineConfig, Refined, image_code, refine_to_silhouette  # noqa: E402

NETWORKS = ("svr_25patches", "svr_points")


def measure(name: str, config: RefineConfig, limit: int | None = None) -> dict:
    """Per test shape: Chamfer x10^3 before and after, silhouette loss before and after, for checkpoint ``name``
    (a laptop checkpoint's name, or a checkpoint file). "Before" is the network's output for the render encoded on
    its own; ``evaluate`` encodes 8 renders at a time, and under bf16 that can move the mean in its second
    decimal."""
    path = LAPTOP_DIR / f"{name}.pt" if name in NETWORKS else Path(name)
    model = load(path)
    cfg = model.cfg
    data = ShapeNetDataset(split="test", n_points=cfg.n_input_points, seed=cfg.seed, with_normals=False)
    rows, cpu = [], time.process_time()
    for i in range(len(data) if limit is None else limit):
        record, gt = data.records[i], data[i]["points"][None]
        rgba, view = formats.read_render(record.image_dir, 0), formats.read_render_view(record.image_dir, 0)
        before = Refined(model, image_code(model, rgba), config)  # the network's own code: the fit's start
        refined = refine_to_silhouette(model, rgba, view, config, latent=before.latent, progress=False)
        cds = [chamfer_distance(r.points()[None, :, :3], gt).loss.item() * 1e3 for r in (before, refined)]
        rows.append(
            {
                "shape": record.name,
                "chamfer_before": cds[0],
                "chamfer_after": cds[1],
                "silhouette_before": refined.losses[0] * 1e3,
                "silhouette_after": refined.losses[-1] * 1e3,
            }
        )
        print(
            f"{name} {record.name[:40]:40s} CD {cds[0]:6.2f} -> {cds[1]:6.2f}   silhouette "
            f"{rows[-1]['silhouette_before']:.2f} -> {rows[-1]['silhouette_after']:.2f}",
            flush=True,
        )
    mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "shape"}
    return {"checkpoint": name, **mean, "n_shapes": len(rows), "cpu_seconds": time.process_time() - cpu, "shapes": rows}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--lr", type=float, default=1e-2)
    parser.add_argument(
        "--networks",
        default=",".join(NETWORKS),
        help="comma-separated laptop checkpoint names or checkpoint files (default: %(default)s)",
    )
    parser.add_argument("--limit", type=int, default=None, help="only the first N test shapes (a quick check)")
    parser.add_argument(
        "--out",
        default=None,
        help="JSON file (default: benchmarks/svr_silhouette.json for the "
        "default networks on every test shape, else none)",
    )
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    config = RefineConfig(steps=args.steps, lr=args.lr)
    result = {
        "steps": args.steps,
        "lr": args.lr,
        "n_points": config.n_points,
        "networks": {name: measure(name, config, args.limit) for name in args.networks.split(",")},
    }
    for name, r in result["networks"].items():
        print(
            json.dumps(
                {
                    "checkpoint": name,
                    "chamfer_before": round(r["chamfer_before"], 3),
                    "chamfer_after": round(r["chamfer_after"], 3),
                    "n_shapes": r["n_shapes"],
                    "cpu_seconds": round(r["cpu_seconds"], 1),
                }
            )
        )
    out = args.out or (
        REPO / "benchmarks" / "svr_silhouette.json"
        if args.limit is None and args.networks == ",".join(NETWORKS)
        else None
    )
    if out is not None:
        out = Path(out)
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(result, indent=1) + "\n")
        tmp.replace(out)
    return result


if __name__ == "__main__":
    main()
