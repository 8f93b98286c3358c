"""Orientation found, not asked (``atlasnet_lib.orientation``), measured: a user's file in another frame and units,
reconstructed with ``up="auto"`` against the same reconstruction given the true frame.

    python benchmarks/orientation.py                   # 26 CC0 test objects + 10 test bodies, 4 rotations each
    python benchmarks/orientation.py --quick           # a few shapes, while developing
    python benchmarks/orientation.py --out rows.json   # also the per-shape rows (benchmarks/orientation.json)

Each case is one shape under one of the 23 non-identity axis-aligned rotations (4 per shape, drawn with a fixed
seed), scaled and moved by a random amount: a file exported in another frame and other units. Its points are split
once: 2,500 *held-out* points that are never given to the network, and the rest, which is the "file". Two arms
reconstruct the file with the same ``refine=100`` steps and the same seed:

- ``auto``: the rotation is searched (``search_orientation``), then the shape refined in the frame it chose;
- ``true``: the true frame is given (``up`` / ``front``, as a user who knows the file's axes would pass them).

Both are scored by the Chamfer distance from their output, mapped back to the file's own frame and units, to the
held-out points; the printed ratio Chamfer(auto) / Chamfer(true) is unit-free. ``seconds`` are wall time of each
whole reconstruction (``cpu_seconds``: this process's CPU time); the time ratio is auto's over true's (a plain
``refine=100``), summed over the cases, both timed in this run, each arm first in every other case. A case counts
as "true" when the search chose the true rotation, "equivalent" when it chose another one whose result is as good or
better (ratio <= ``EQUIVALENT``: a symmetric shape, a frame the network was trained in -- the objects' training
mirrored X and Z, i.e. also turned them half a turn about Y -- or one it simply fits better), "worse" otherwise.
The last printed line is the JSON summary.
"""

from __future__ import annotations

import argparse
import inspect
import json
import time
from pathlib import Path

import numpy as np
import torch

import atlasnet_lib as an
from atlasnet_lib.inputs import frame_rotation
from atlasnet_lib.losses import chamfer_distance
from atlasnet_lib.orientation import ROTATIONS, rotation_axes, search_orientation

ROTATIONS_PER_SHAPE = 4
REFINE_STEPS = 100
HELD_OUT = 2500
FILE_POINTS = 30_000  # points of a body's "file" (a surface sample; the objects' files are their 30,000-point scans)
EQUIVALENT = 1.05  # a different rotation whose Chamfer is within 5 % of the true frame's counts as equivalent
SEED = 0
SETS = {"objects": ("ae_25patches", None), "humans": ("humans_25patches", 10)}  # checkpoint, shapes (None: all)


def shapes(kind: str, n: int | None):
    """(name, points [M, 3] float64 in the training frame and units) of the test shapes of ``kind``."""
    if kind == "objects":
        from atlasnet_lib.data import ShapeNetDataset, preprocess_objects

        preprocess_objects()
        ds = ShapeNetDataset(split="test", n_points=2500)
        for i in range(len(ds) if n is None else min(n, len(ds))):
            yield ds.records[i].name, np.asarray(ds.raw_cloud(i)[0], np.float64)
    else:
        from atlasnet_lib.data import HumansDataset
        from atlasnet_lib.data.dataset import sample_surface

        ds = HumansDataset(split="test", n_points=2500)
        for i in range(len(ds) if n is None else min(n, len(ds))):
            V, F = ds.raw_mesh(i)
            points, _ = sample_surface(V, F, FILE_POINTS, np.random.default_rng([SEED, i]))
            yield ds.records[i].name, np.asarray(points, np.float64)


def user_file(points: np.ndarray, rotation: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(the file's points, held-out points), both in the file's frame: canonical = rotation @ file point, then a
    random scale (x0.01 to x100) and offset (up to 10 shape sizes)."""
    size = np.linalg.norm(points - points.mean(0), axis=1).max()
    scale = 10.0 ** rng.uniform(-2, 2)
    offset = rng.uniform(-10, 10, 3) * size * scale
    file = (points @ rotation) * scale + offset  # row vectors: (R.T @ p) for every p
    held = rng.choice(len(file), HELD_OUT, replace=False)
    rest = np.setdiff1d(np.arange(len(file)), held)
    return file[rest], file[held]


def reconstruct(model, file_points: np.ndarray, up: str | None, front: str | None = None):
    """(output vertices [K, 3] in the file's frame and units, the rotation used, {"wall", "cpu"} seconds, the frame
    report) of the public ``reconstruct`` with ``refine=REFINE_STEPS``; ``up="auto"`` searches the frame. CPU
    seconds are this process's (all its threads): on a shared machine they vary far less than wall time, which
    also counts the time other processes held the cores."""
    started, cpu = time.perf_counter(), time.process_time()
    result = an.reconstruct(model, file_points, refine=REFINE_STEPS, up=up, front=front, seed=SEED)
    seconds = {"wall": time.perf_counter() - started, "cpu": time.process_time() - cpu}
    frame = result.report["frame"]
    rotation = frame_rotation(frame["up"], frame["front"], model.record.frame)
    return result.vertices.astype(np.float64), np.eye(3) if rotation is None else rotation, seconds, frame


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    return chamfer_distance(torch.from_numpy(a)[None], torch.from_numpy(b)[None]).loss.item()


def run(quick: bool) -> tuple[dict, list[dict]]:
    rows = []
    for kind, (checkpoint, n) in SETS.items():
        model = an.pretrained(checkpoint)
        an.reconstruct(model, np.random.default_rng(0).normal(size=(3000, 3)), refine=2, up="auto")  # warm-up
        for s, (name, points) in enumerate(shapes(kind, 2 if quick else n)):
            rng = np.random.default_rng([SEED, s, {"objects": 0, "humans": 1}[kind]])
            drawn = rng.choice(np.arange(1, len(ROTATIONS)), 1 if quick else ROTATIONS_PER_SHAPE, replace=False)
            for r in drawn:
                true = ROTATIONS[r]
                file, held = user_file(points, true, rng)
                arms = {
                    "true": lambda: reconstruct(model, file, *rotation_axes(true, kind)),
                    "auto": lambda: reconstruct(model, file, "auto"),
                }
                # each arm goes first in every other case, so neither is timed on a colder or busier machine
                done = {arm: arms[arm]() for arm in (("true", "auto") if len(rows) % 2 == 0 else ("auto", "true"))}
                (out_true, _, sec_true, _), (out_auto, chosen, sec_auto, frame) = done["true"], done["auto"]
                cd_true, cd_auto = chamfer(out_true, held), chamfer(out_auto, held)
                index = int(np.flatnonzero((ROTATIONS == chosen).all((1, 2)))[0])
                rows.append(
                    {
                        "set": kind,
                        "shape": name,
                        "true_rotation": int(r),
                        "chosen_rotation": index,
                        "true_frame": "up={} front={}".format(*rotation_axes(true, kind)),
                        "chosen_frame": "up={} front={}".format(*rotation_axes(chosen, kind)),
                        "chamfer_auto": cd_auto,
                        "chamfer_true": cd_true,
                        "ratio": cd_auto / cd_true,
                        "seconds_auto": round(sec_auto["wall"], 3),
                        "seconds_true": round(sec_true["wall"], 3),
                        "seconds_search": frame.get("seconds"),
                        "cpu_seconds_auto": round(sec_auto["cpu"], 3),
                        "cpu_seconds_true": round(sec_true["cpu"], 3),
                    }
                )
                print(json.dumps(rows[-1]), flush=True)
    return summary(rows), rows


def summary(rows: list[dict]) -> dict:
    ratio = np.array([r["ratio"] for r in rows])
    true = np.array([r["chosen_rotation"] == r["true_rotation"] for r in rows])
    equivalent = ~true & (ratio <= EQUIVALENT)
    sec_auto, sec_true, cpu_auto, cpu_true = (
        np.array([r[k] for r in rows]) for k in ("seconds_auto", "seconds_true", "cpu_seconds_auto", "cpu_seconds_true")
    )
    out = {
        "cases": len(rows),
        "shapes": len({(r["set"], r["shape"]) for r in rows}),
        "chamfer_ratio_median": round(float(np.median(ratio)), 4),
        "chamfer_ratio_p90": round(float(np.percentile(ratio, 90)), 4),
        "chamfer_ratio_max": round(float(ratio.max()), 4),
        "time_ratio": round(float(sec_auto.sum() / sec_true.sum()), 3),
        "time_ratio_median": round(float(np.median(sec_auto / sec_true)), 3),
        "cpu_time_ratio": round(float(cpu_auto.sum() / cpu_true.sum()), 3),
        "cpu_time_ratio_median": round(float(np.median(cpu_auto / cpu_true)), 3),
        "seconds_true_per_shape": round(float(sec_true.mean()), 2),
        "seconds_auto_per_shape": round(float(sec_auto.mean()), 2),
        "chose_true": int(true.sum()),
        "chose_equivalent": int(equivalent.sum()),
        "chose_worse": int((~true & ~equivalent).sum()),
    }
    for kind in SETS:
        mine = np.array([r["set"] == kind for r in rows])
        if mine.any():
            out[kind] = {
                "cases": int(mine.sum()),
                "chamfer_ratio_median": round(float(np.median(ratio[mine])), 4),
                "chamfer_ratio_p90": round(float(np.percentile(ratio[mine], 90)), 4),
                "chose_true": int(true[mine].sum()),
                "chose_equivalent": int(equivalent[mine].sum()),
            }
    search = inspect.signature(search_orientation).parameters
    out["search"] = {k: search[k].default for k in ("steps", "keep", "n_points")}
    out["refine_steps"] = REFINE_STEPS
    out["torch_threads"] = torch.get_num_threads()
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="two shapes of each set, one rotation each")
    parser.add_argument("--out", type=Path, help="write the summary and the per-shape rows to this JSON file")
    args = parser.parse_args(argv)
    result, rows = run(args.quick)
    if args.out is not None:
        from atlasnet_lib.files import atomic_write

        text = json.dumps({"summary": result, "rows": rows}, indent=1) + "\n"
        atomic_write(args.out, lambda tmp: Path(tmp).write_text(text))
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
