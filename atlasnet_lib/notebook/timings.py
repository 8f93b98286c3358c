"""How long the main job and each notebook cell took, read from the main job's ``summary.json``.

    python -m atlasnet_lib.notebook.timings [--summary out/notebooks/summary.json] [--top 3] [--readme]

prints each notebook's minutes and its slowest cells; ``--readme`` also rewrites the timings table between the
``<!-- timings ... -->`` and ``<!-- /timings -->`` markers of README.md and notebooks/README.md from it.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from ..checkout import NOTEBOOK_DIR, OUT_DIR, REPO
from ..data.paths import atomic_write

__all__ = ["read_summary", "slowest_cells", "format_slowest", "timings_table", "update_readme"]

MARKERS = re.compile(r"(<!-- timings[^>]*-->\n)(.*?)(<!-- /timings -->)", re.S)


def read_summary(path: str | Path = OUT_DIR / "notebooks" / "summary.json") -> dict:
    """The main job's record; an error naming the file when it is missing or was written by a quick run."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no main-job record; run `bash run.sh main` first")
    summary = json.loads(path.read_text())
    missing = [name for name, nb in summary.get("notebooks", {}).items() if "cells" not in nb]
    if missing:
        raise ValueError(f"{path}: no cell times for {missing}; run the main job again to record them")
    return summary


def slowest_cells(summary: dict, top: int = 3) -> dict[str, list[tuple[int, float]]]:
    """{notebook: [(cell index, seconds), ...]} of the ``top`` slowest cells of each notebook, slowest first."""
    out = {}
    for name, nb in sorted(summary["notebooks"].items()):
        timed = [(i, s) for i, s in enumerate(nb["cells"]) if s is not None]
        out[name] = sorted(timed, key=lambda c: -c[1])[:top]
    return out


def format_slowest(summary: dict, top: int = 3) -> str:
    """One line per notebook (its minutes and slowest cells), then the main job's wall time and slowest cell."""
    lines = [f"{'notebook':22s} {'minutes':>7s}  slowest cells (cell: seconds)"]
    worst = (None, -1, -1.0)
    for name, cells in slowest_cells(summary, top).items():
        minutes = summary["notebooks"][name]["seconds"] / 60
        lines.append(f"{name:22s} {minutes:7.1f}  " + ", ".join(f"{i}: {s:.0f}" for i, s in cells))
        if cells and cells[0][1] > worst[2]:
            worst = (name, *cells[0])
    mode = "quick mode, " if summary.get("quick") else ""
    lines.append(f"main job: {summary['seconds'] / 60:.1f} minutes ({mode}{summary['jobs']} notebooks at a time); "
                 f"slowest cell: {worst[0]} cell {worst[1]}, {worst[2]:.0f} s")
    return "\n".join(lines)


def timings_table(summary: dict) -> str:
    """The markdown table the READMEs carry."""
    rows = ["| notebook | minutes | slowest cell (s) |", "|---|---:|---:|"]
    for name, cells in slowest_cells(summary, 1).items():
        rows.append(f"| {name} | {summary['notebooks'][name]['seconds'] / 60:.1f} | {cells[0][1]:.0f} |")
    rows.append("")
    rows.append(f"The main job runs {summary['jobs']} notebooks at a time and took "
                f"{summary['seconds'] / 60:.1f} minutes on {summary.get('cpu_count', '?')} CPU cores.")
    return "\n".join(rows) + "\n"


def update_readme(summary: dict, paths=(REPO / "README.md", NOTEBOOK_DIR / "README.md")) -> list[Path]:
    """Rewrite the timings block of each file that has one; returns the files changed."""
    if summary.get("quick"):
        raise ValueError("the READMEs quote the main job, not a quick run: run `bash run.sh main`")
    changed = []
    for path in map(Path, paths):
        text = path.read_text()
        new = MARKERS.sub(lambda m: m.group(1) + timings_table(summary) + m.group(3), text)
        if new != text:
            atomic_write(path, lambda tmp, new=new: Path(tmp).write_text(new))
            changed.append(path)
    return changed


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m atlasnet_lib.notebook.timings", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--summary", default=str(OUT_DIR / "notebooks" / "summary.json"))
    parser.add_argument("--top", type=int, default=3)
    parser.add_argument("--readme", action="store_true", help="rewrite the READMEs' timings tables")
    args = parser.parse_args(argv)
    summary = read_summary(args.summary)
    print(format_slowest(summary, args.top))
    if args.readme:
        for path in update_readme(summary):
            print(f"updated {path.relative_to(REPO) if path.is_relative_to(REPO) else path}")


if __name__ == "__main__":
    main()
