"""Test-time refinement (``atlasnet_lib.refine``), measured: Chamfer to held-out points and seconds per shape.

    python benchmarks/refine.py objects     # ae_25patches on the 26 CC0 test shapes -> benchmarks/refine/objects.json
    python benchmarks/refine.py humans      # humans_ref_human, correspondences on the 100 test pairs -> humans.json
    python benchmarks/refine.py batched     # refine_many vs refine one by one, 8 test shapes -> batched.json
    python benchmarks/refine.py --plot      # benchmarks/refine.png from the JSONs

Fair measurement: the refinement sees the encoder's 2,500 input points of a shape; every Chamfer printed here is
between the refined surface (regular template grid, 2,500 points) and 2,500 *other* points of the same shape
(``ShapeDataset.held_out_points``: the rest of the 30,000-point scan for the objects, an independent surface
sample for the bodies). The feed-forward row is measured the same way. The floor is the *oracle*: two independent
2,500-point samples of the true shape. Seconds are wall time of the refinement loop per shape on this machine.

Humans: the reference-human network's template vertex i, carried to body B by B's (refined) atlas, against B's
true vertex i, in cm, over the 100 ordered pairs of the 50 unseen bodies that notebook 05 uses.
The last printed line of each part is its JSON summary.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from atlasnet_lib.api import load
from atlasnet_lib.losses import chamfer_distance
from atlasnet_lib.paper.correspondence_benchmark import correspondence_benchmark
from atlasnet_lib.paper.notebook import LAPTOP_DIR as CHECKPOINTS
from atlasnet_lib.refine import RefineConfig, refine, refine_many

HERE = Path(__file__).resolve().parent
OUT = HERE / "refine"
VARIANTS = {"latent": RefineConfig(what="latent"), "latent+decoder": RefineConfig(what="latent+decoder")}


def _write(name: str, record: dict) -> None:
    OUT.mkdir(exist_ok=True)
    tmp = OUT / f".{name}.json.tmp"
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    tmp.replace(OUT / f"{name}.json")
    print(json.dumps({k: v for k, v in record.items() if k != "curves"}))


def objects(n_shapes: int | None, checkpoint: str = "ae_25patches") -> dict:
    from tqdm import tqdm

    from atlasnet_lib.data import ShapeNetDataset, preprocess_objects

    preprocess_objects()
    model = load(CHECKPOINTS / f"{checkpoint}.pt")
    cfg = model.cfg
    ds = ShapeNetDataset(split="test", n_points=cfg.n_input_points, seed=cfg.seed)
    n = len(ds) if n_shapes is None else min(n_shapes, len(ds))
    rows = {"feed-forward": [], "oracle": [], **{k: [] for k in VARIANTS}}
    seconds = {k: [] for k in VARIANTS}
    curves = {k: [] for k in VARIANTS}
    for i in tqdm(range(n), desc="objects"):
        points = ds[i]["points"]
        held = torch.from_numpy(ds.held_out_points(i))
        start = refine(model, points, RefineConfig(steps=0), progress=False)
        rows["feed-forward"].append(chamfer_distance(start.points()[None], held[None]).loss.item())
        rows["oracle"].append(chamfer_distance(points[None], held[None]).loss.item())
        for name, config in VARIANTS.items():
            r = refine(model, points, config, progress=False, held_out=held)
            rows[name].append(r.held_out[-1][1])
            seconds[name].append(r.seconds)
            curves[name].append(r.held_out)
    record = {
        "checkpoint": checkpoint,
        "n_shapes": n,
        "split": "test (CC0 objects)",
        "torch_threads": torch.get_num_threads(),
        "chamfer_x1e3": {k: round(float(np.mean(v)) * 1e3, 3) for k, v in rows.items()},
        "seconds_per_shape": {k: round(float(np.mean(v)), 2) for k, v in seconds.items()},
        "configs": {k: vars(c) for k, c in VARIANTS.items()},
        "curves": {
            k: {
                "steps": [s for s, _ in c[0]],
                "chamfer_x1e3": [round(float(np.mean([cv[j][1] for cv in c])) * 1e3, 4) for j in range(len(c[0]))],
            }
            for k, c in curves.items()
        },
    }
    _write("objects", record)
    return record


def humans(n_pairs: int, checkpoint: str = "humans_ref_human") -> dict:
    from atlasnet_lib import correspondences as corr
    from atlasnet_lib.data import HumansDataset

    model = load(CHECKPOINTS / f"{checkpoint}.pt")

    cfg = model.cfg
    bodies = HumansDataset(split="test", n_points=cfg.n_input_points, seed=cfg.seed)
    pairs = corr.random_pairs(len(bodies), n_pairs, seed=0)
    names = {"feed-forward": None, **VARIANTS}
    t0 = time.perf_counter()
    bench = correspondence_benchmark(
        bodies, pairs, {k: model for k in names}, seed=0, refinements={k: c for k, c in names.items() if c is not None}
    )
    cm = {k: float((e * bench["scale"][:, None] * 100).mean()) for k, e in bench["errors"].items()}
    chamfer = {k: [] for k in names}
    for i in bench["bodies"]:
        points, held = bodies[i]["points"], torch.from_numpy(bodies.held_out_points(i))
        for k, c in names.items():
            r = refine(model, points, c or RefineConfig(steps=0), progress=False)
            chamfer[k].append(chamfer_distance(r.points()[None], held[None]).loss.item())
    record = {
        "checkpoint": checkpoint,
        "n_pairs": len(pairs),
        "n_bodies": len(bench["bodies"]),
        "template_vertices_cm": {k: round(cm[f"{k}, template vertices"], 3) for k in names},
        "through_atlas_snapped_cm": {k: round(cm[f"{k} + snap"], 3) for k in names},
        "nn_after_icp_cm": round(cm["NN after ICP"], 3),
        "nn_no_alignment_cm": round(cm["NN, no alignment"], 3),
        "chamfer_x1e4": {k: round(float(np.mean(v)) * 1e4, 3) for k, v in chamfer.items()},
        "configs": {k: vars(c) for k, c in VARIANTS.items()},
        "seconds_total": round(time.perf_counter() - t0, 1),
    }
    _write("humans", record)
    return record


def batched(n_shapes: int | None, checkpoint: str = "ae_25patches") -> dict:
    """``refine_many`` (all shapes in shared network calls) against ``refine`` one shape at a time: wall seconds per
    shape and the held-out Chamfer of each, on the first ``n_shapes`` test shapes (default 8)."""
    from atlasnet_lib.data import ShapeNetDataset, preprocess_objects

    preprocess_objects()
    model = load(CHECKPOINTS / f"{checkpoint}.pt")
    cfg = model.cfg
    ds = ShapeNetDataset(split="test", n_points=cfg.n_input_points, seed=cfg.seed)
    n = min(n_shapes or 8, len(ds))
    points = torch.stack([ds[i]["points"] for i in range(n)])
    held = [torch.from_numpy(ds.held_out_points(i)) for i in range(n)]
    out = {}
    for name, config in VARIANTS.items():
        t = time.perf_counter()
        alone = [refine(model, p, config, progress=False) for p in points]
        t_alone = time.perf_counter() - t
        t = time.perf_counter()
        together = refine_many(model, points, config, progress=False)
        t_together = time.perf_counter() - t
        cd = {
            k: round(
                float(np.mean([chamfer_distance(r.points()[None], h[None]).loss.item() for r, h in zip(rs, held)]))
                * 1e3,
                3,
            )
            for k, rs in (("refine", alone), ("refine_many", together))
        }
        out[name] = {
            "seconds_per_shape": {"refine": round(t_alone / n, 3), "refine_many": round(t_together / n, 3)},
            "speedup": round(t_alone / t_together, 2),
            "chamfer_x1e3": cd,
        }
    record = {
        "checkpoint": checkpoint,
        "n_shapes": n,
        "torch_threads": torch.get_num_threads(),
        "variants": out,
        "configs": {k: vars(c) for k, c in VARIANTS.items()},
    }
    _write("batched", record)
    return record


def plot() -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = json.loads((OUT / "objects.json").read_text())
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for name, c in rec["curves"].items():
        ax.plot(
            c["steps"],
            c["chamfer_x1e3"],
            marker="o",
            ms=3,
            label=f"{name} ({rec['seconds_per_shape'][name]:.1f} s/shape)",
        )
    ax.axhline(rec["chamfer_x1e3"]["oracle"], color="k", ls=":", label="oracle (two samples of the true shape)")
    ax.set_xlabel("refinement steps")
    ax.set_ylabel("Chamfer to held-out points (x 10^3)")
    ax.set_title(f"{rec['checkpoint']}, {rec['n_shapes']} CC0 test shapes")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = HERE / "refine.png"
    fig.savefig(path)
    print(path)
    return path


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("part", nargs="?", choices=["objects", "humans", "batched"])
    p.add_argument("--shapes", type=int, default=None, help="objects / batched: only the first N test shapes")
    p.add_argument("--pairs", type=int, default=100, help="humans: ordered test pairs")
    p.add_argument("--plot", action="store_true")
    args = p.parse_args()
    if args.part == "objects":
        objects(args.shapes)
    elif args.part == "humans":
        humans(args.pairs)
    elif args.part == "batched":
        batched(args.shapes)
    if args.plot:
        plot()
    if not args.part and not args.plot:
        p.error("name a part (objects, humans) or --plot")
