"""``python -m atlasnet_lib.paper reproduce | results | notebooks | demo``: the paper's reproduction from the command
line -- Table 1 and the FAUST table with the paper's claims checked, the kept results of ``results/``, the notebook
sequence (the main job) and the direct-fit demo of section 3. The library's own commands (``train``, ``evaluate``,
``reconstruct``, ``correspond``) are ``python -m atlasnet_lib``'s (:mod:`atlasnet_lib.cli`); these run through the
same driver, so a mistake is one ``error: ...`` line and exit code 2 here too.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from .. import checkout, data
from ..cli import UsageError, command_parser, positive
from ..cli import main as run_command
from . import results
from .fitting import FitConfig
from .notebook import sequence
from .notebook.demo import run_demo

__all__ = ["main", "build_parser"]


def cmd_reproduce(args) -> dict:
    if args.checkpoints is None:
        if not checkout.in_checkout():
            raise UsageError(
                "reproduce: give --checkpoints DIR (the default, checkpoints/laptop, is a folder of a "
                "clone of the project)"
            )
        checkpoints = checkout.LAPTOP_DIR
    else:
        checkpoints = Path(args.checkpoints)
    return results.reproduce(checkpoints, quick=args.quick, progress=not args.quiet, device=args.device)


def cmd_demo(args) -> dict:
    config = FitConfig(
        n_patches=1 if args.sphere else args.patches,
        template="sphere" if args.sphere else "square",
        steps=args.steps,
        seed=args.seed,
    )
    return run_demo(args.out, args.shape, config, mesh_points=args.mesh_points)


def _reproduce_parser(sub) -> None:
    """``reproduce``: where the checkpoints are, how much to measure."""
    rp = sub.add_parser("reproduce", help="Table 1 and FAUST analogues from the checkpoints, with the paper's claims")
    rp.add_argument("--quick", action="store_true", help="a few test shapes and fewer samples (for tests)")
    rp.add_argument(
        "--checkpoints",
        default=None,
        metavar="DIR",
        help="folder of the <name>.pt checkpoints (default: the project's checkpoints/laptop)",
    )
    rp.add_argument("--device", default="cpu")
    rp.add_argument("--quiet", action="store_true")


def _notebooks_parser(sub) -> None:
    """``notebooks``: which notebooks, where, how many at once."""
    nb = sub.add_parser("notebooks", help="execute the notebook sequence; write executed copies and figures")
    nb.add_argument("--out", default="out/notebooks", help="output folder (default: out/notebooks)")
    nb.add_argument("--only", default=None, help="comma-separated notebook numbers, e.g. 01,03 (default: all)")
    nb.add_argument("--quick", action="store_true", help="ATLASNET_QUICK=1: smaller runs, every cell executed")
    nb.add_argument("--timeout", type=positive(int), default=1800, help="seconds allowed per cell")
    nb.add_argument(
        "--jobs",
        type=positive(int),
        default=min(2, os.cpu_count() or 1),
        help="notebooks executed at once, each kernel with cpu_count / jobs threads (default: 2 when the "
        "machine has 2 cores or more: one notebook alone leaves the second core idle most of the "
        "time)",
    )
    nb.add_argument(
        "--threads",
        type=positive(int),
        default=None,
        help="threads of each kernel (OMP_NUM_THREADS; default: the cores divided among the jobs)",
    )


def _results_parser(sub) -> None:
    """``results``: which kept results, and whether to recompute them regardless."""
    r = sub.add_parser(
        "results",
        help="compute the notebooks' expensive results into results/ (missing or stale ones; all with --recompute)",
    )
    r.add_argument("names", nargs="*", help="which (default: all of atlasnet_lib.paper.results.NAMES)")
    r.add_argument("--recompute", action="store_true", help="compute even where the kept result is current")
    r.add_argument("--quiet", action="store_true")


def _demo_parser(sub) -> None:
    """``demo``: the shape, the template and the optimisation of a direct fit."""
    d = sub.add_parser("demo", help="fit AtlasNet patches directly to one shape; write a PLY mesh and a PNG")
    d.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    d.add_argument("--shape", default=None, help="mesh file to fit (default: an airplane of the CC0 set)")
    d.add_argument("--patches", type=positive(int), default=10, help="number of square patches K")
    d.add_argument("--sphere", action="store_true", help="deform one sphere instead of K squares")
    d.add_argument("--steps", type=positive(int), default=1500, help="optimisation steps")
    d.add_argument("--mesh-points", type=positive(int), default=22_500, help="vertices of the output mesh")
    d.add_argument("--seed", type=int, default=0)


def cmd_notebooks(args) -> dict:
    only = [o.strip() for o in args.only.split(",") if o.strip()] if args.only else None
    # Built here, once, before any kernel starts: the notebooks run two at a time, and on a fresh clone one that
    # reads a cache would otherwise start while another is still building it (05 beside 01 did, and failed).
    data.ensure_caches()
    summary = sequence.run_sequence(
        args.out, only=only, quick=args.quick, timeout=args.timeout, jobs=args.jobs, threads=args.threads
    )
    print(f"executed notebooks and figures in {Path(args.out).resolve()}")
    return summary


def cmd_results(args) -> dict:
    """The notebooks' kept results (atlasnet_lib.paper.results): computed where missing or stale, or all anew."""
    unknown = [n for n in args.names if n not in results.NAMES]
    if unknown:
        raise UsageError(f"results: unknown result(s) {', '.join(unknown)}; have {', '.join(results.NAMES)}")
    kept = results.compute(args.names or None, recompute=args.recompute, progress=not args.quiet)
    for k in kept.values():
        print(k.note)
    return {
        name: {"read_back": k.read_back, "path": str(k.path), "cpu_seconds": k.cpu_seconds} for name, k in kept.items()
    }


def build_parser() -> argparse.ArgumentParser:
    return command_parser(
        "python -m atlasnet_lib.paper", __doc__, (_reproduce_parser, _notebooks_parser, _results_parser, _demo_parser)
    )


COMMANDS = {"demo": cmd_demo, "reproduce": cmd_reproduce, "notebooks": cmd_notebooks, "results": cmd_results}


def main(argv: list[str] | None = None) -> int:
    return run_command(argv, build_parser(), COMMANDS)
