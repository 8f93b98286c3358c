"""Command line: ``python -m atlasnet_lib <command>``. Until the notebooks land, the main job is ``demo``."""

from __future__ import annotations

import argparse
import json
import sys


def _positive(kind):
    def parse(text: str):
        value = kind(text)
        if value <= 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        return value
    return parse


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m atlasnet_lib", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="fit AtlasNet patches directly to one shape; write a PLY mesh and a PNG")
    demo.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    demo.add_argument("--shape", default=None, help="mesh file to fit (default: an airplane of the CC0 set)")
    demo.add_argument("--patches", type=_positive(int), default=10, help="number of square patches K")
    demo.add_argument("--sphere", action="store_true", help="deform one sphere instead of K squares")
    demo.add_argument("--steps", type=_positive(int), default=1500, help="optimisation steps")
    demo.add_argument("--mesh-points", type=_positive(int), default=22_500, help="vertices of the output mesh")
    demo.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    if args.command == "demo":
        from .demo import run_demo
        from .fitting import FitConfig

        try:
            config = FitConfig(n_patches=1 if args.sphere else args.patches,
                               template="sphere" if args.sphere else "square", steps=args.steps, seed=args.seed)
            summary = run_demo(args.out, args.shape, config, mesh_points=args.mesh_points)
        except (FileNotFoundError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
