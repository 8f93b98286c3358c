"""Preprocessing cost on this machine: the CC0 object set (virtual scan + 24 renders per shape) and the anny body
set (2,300 bodies by default), rebuilt from scratch into a temporary cache. Last line: a JSON object.

    python benchmarks/preprocess.py [--workers 2] [--keep DIR] [--only objects|humans]
"""

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path


def tree_mb(path):
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file()) / 1e6


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", default=None, help="build here instead of a temporary folder, and keep it")
    ap.add_argument("--only", choices=("objects", "humans"), default=None, help="build just one of the two")
    args = ap.parse_args()

    from atlasnet_lib.data import configure_anny_cache, formats
    from atlasnet_lib.data.humans import build_humans, read_humans
    from atlasnet_lib.data.objects import preprocess_objects

    anny_cache = configure_anny_cache()  # shared, so anny's one-off construction is not what we time
    cache = Path(args.keep or tempfile.mkdtemp(prefix="atlasnet_bench_"))
    result = {"workers": args.workers, "cpu_count": os.cpu_count()}
    try:
        if args.only != "humans":
            t = time.perf_counter()
            report = preprocess_objects(cache=cache, workers=args.workers, seed=args.seed, force=True)
            objects_s = time.perf_counter() - t
            shapes = formats.list_atlasnet(cache)
            n_points = sum(len(formats.read_points(formats.points_path(cache, s, i))[0]) for _, s, i in shapes)
            n_renders = sum(formats.count_renders(formats.rendering_dir(cache, s, i)) for _, s, i in shapes)
            result.update(
                {
                    "objects_seconds": round(objects_s, 1),
                    "objects": len(shapes),
                    "objects_skipped": len(report["skipped"]),
                    "points_per_object": n_points // max(1, len(shapes)),
                    "renders": n_renders,
                    "cache_mb_objects": round(tree_mb(cache), 1),
                }
            )
        if args.only != "objects":
            t = time.perf_counter()
            path, _, anny_construct_s = build_humans(cache=cache, seed=args.seed, force=True)
            humans_s = time.perf_counter() - t
            bodies = read_humans(cache, seed=args.seed, build=False)
            result.update(
                {
                    "humans_seconds": round(humans_s, 1),
                    "humans_anny_construction_seconds": round(anny_construct_s, 1),
                    "bodies": len(bodies["phenotypes"]),
                    "bodies_train": len(bodies["train_ids"]),
                    "bodies_test": len(bodies["test_ids"]),
                    "humans_quantization_max_error_mm": round(float(bodies["quantization_max_error_m"]) * 1e3, 4),
                    "cache_mb_humans": round(path.stat().st_size / 1e6, 1),
                }
            )
        result.update({"cache_mb_total": round(tree_mb(cache), 1), "anny_cache_mb": round(tree_mb(anny_cache), 1)})
    finally:
        if not args.keep:
            shutil.rmtree(cache, ignore_errors=True)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
