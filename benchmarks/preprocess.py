"""Preprocessing cost on this machine: the CC0 object set (virtual scan + 24 renders per shape) and the 300
anny bodies, rebuilt from scratch into a temporary cache. Last line: a JSON object.

    python benchmarks/preprocess.py [--workers 2] [--keep DIR]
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
    args = ap.parse_args()

    from atlasnet_lib.data import configure_anny_cache, formats
    from atlasnet_lib.data.humans import build_humans
    from atlasnet_lib.data.objects import preprocess_objects

    anny_cache = configure_anny_cache()    # shared, so anny's one-off construction is not what we time
    cache = Path(args.keep or tempfile.mkdtemp(prefix="atlasnet_bench_"))
    try:
        t = time.perf_counter()
        report = preprocess_objects(cache=cache, workers=args.workers, seed=args.seed, force=True)
        objects_s = time.perf_counter() - t
        objects_mb = tree_mb(cache)
        t = time.perf_counter()
        _, _, anny_construct_s = build_humans(cache=cache, seed=args.seed, force=True)
        humans_s = time.perf_counter() - t
        shapes = formats.list_atlasnet(cache)
        n_points = sum(len(formats.read_points(formats.points_path(cache, s, i))[0]) for _, s, i in shapes)
        n_renders = sum(formats.count_renders(formats.rendering_dir(cache, s, i)) for _, s, i in shapes)
        result = {
            "objects_seconds": round(objects_s, 1), "humans_seconds": round(humans_s, 1),
            "humans_anny_construction_seconds": round(anny_construct_s, 1),
            "workers": args.workers, "cpu_count": os.cpu_count(),
            "objects": len(shapes), "objects_skipped": len(report["skipped"]),
            "points_per_object": n_points // max(1, len(shapes)), "renders": n_renders,
            "bodies": 300, "cache_mb_objects": round(objects_mb, 1),
            "cache_mb_humans": round(tree_mb(cache / "humans"), 1),
            "cache_mb_total": round(tree_mb(cache), 1), "anny_cache_mb": round(tree_mb(anny_cache), 1),
        }
    finally:
        if not args.keep:
            shutil.rmtree(cache, ignore_errors=True)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
