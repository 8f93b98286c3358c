"""How long the main job and each notebook cell took, read from the main job's ``summary.json``.

    python -m atlasnet_lib.paper.notebook.timings [--summary out/notebooks/summary.json] [--top 3] [--readme]

prints each notebook's minutes and its slowest cells; ``--readme`` also records the run under its machine class in
``docs/timings.json`` and rewrites the timings table between the ``<!-- timings ... -->`` and ``<!-- /timings -->``
markers of README.md and notebooks/README.md from that file: one column pair per machine class (a CPU with native
bf16, one without), so a class this machine cannot measure keeps the figures last measured on one of its kind.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from ...checkout import NOTEBOOK_DIR, OUT_DIR, REPO
from ...files import atomic_write

__all__ = [
    "read_summary",
    "slowest_cells",
    "format_slowest",
    "record",
    "timings_table",
    "update_readme",
    "TIMINGS_FILE",
]

MARKERS = re.compile(r"(<!-- timings[^>]*-->\n)(.*?)(<!-- /timings -->)", re.S)
TIMINGS_FILE = REPO / "docs" / "timings.json"
CLASSES = ("CPU with native bf16", "CPU without native bf16")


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
    lines.append(
        f"main job: {summary['seconds'] / 60:.1f} minutes ({mode}{summary['jobs']} notebooks at a time); "
        f"slowest cell: {worst[0]} cell {worst[1]}, {worst[2]:.0f} s"
    )
    if "machine_class" in summary:
        lines.append(
            f"machine: {summary['machine_class']}, networks in {summary['precision']}, float32 GEMM "
            f"{summary['gemm_gflops_fp32']:.0f} GFLOP/s"
        )
    return "\n".join(lines)


def record(summary: dict) -> dict:
    """What the READMEs quote of one main job: its machine, precision, minutes and slowest cell per notebook."""
    if summary.get("quick"):
        raise ValueError("the READMEs quote the main job, not a quick run: run `bash run.sh main`")
    missing = [k for k in ("precision", "machine_class", "gemm_gflops_fp32") if k not in summary]
    if missing:
        raise ValueError(f"the main job's record has no {', '.join(missing)}: run the main job again to record them")
    if summary["precision"] == "bf16" and summary["machine_class"] != CLASSES[0]:
        raise ValueError(
            "an emulated bf16 run (bf16 on a CPU without native bf16) is never quoted: run the main "
            "job with ATLASNET_PRECISION=fp32 or auto"
        )
    slowest = slowest_cells(summary, 1)
    return {
        "precision": summary["precision"],
        "gemm_gflops_fp32": summary["gemm_gflops_fp32"],
        "jobs": summary["jobs"],
        "cpu_count": summary.get("cpu_count"),
        "minutes": round(summary["seconds"] / 60, 1),
        "notebooks": {
            name: [round(nb["seconds"] / 60, 1), round(slowest[name][0][1]) if slowest[name] else None]
            for name, nb in sorted(summary["notebooks"].items())
        },
    }


def timings_table(kept: dict) -> str:
    """The markdown table the READMEs carry, from the records of ``docs/timings.json`` ({machine class: record})."""
    classes = [c for c in CLASSES if c in kept] + sorted(set(kept) - set(CLASSES))
    names = sorted({name for c in classes for name in kept[c]["notebooks"]})
    head = "| notebook | " + " | ".join(f"{c}, {kept[c]['precision']}: minutes | slowest cell (s)" for c in classes)
    rows = [head + " |", "|---|" + "---:|---:|" * len(classes)]
    for name in names:
        cells = [kept[c]["notebooks"].get(name, ["-", "-"]) for c in classes]
        rows.append(f"| {name} | " + " | ".join(f"{m} | {s}" for m, s in cells) + " |")
    rows.append("")
    for c in classes:
        r = kept[c]
        rows.append(
            f"- {c} (float32 GEMM {r['gemm_gflops_fp32']:.0f} GFLOP/s), networks in {r['precision']}: the "
            f"main job ran {r['jobs']} notebooks at a time and took {r['minutes']} minutes on "
            f"{r.get('cpu_count', '?')} CPU cores."
        )
    for c in CLASSES:
        if c not in kept:
            rows.append(f"- {c}: not measured yet with this version of the notebooks.")
    return "\n".join(rows) + "\n"


def update_readme(
    summary: dict, paths=(REPO / "README.md", NOTEBOOK_DIR / "README.md"), kept_file: Path = TIMINGS_FILE
) -> list[Path]:
    """Record ``summary`` under its machine class in ``kept_file``, then rewrite the timings block of each file
    that has one; returns the files changed."""
    kept = json.loads(Path(kept_file).read_text()) if Path(kept_file).is_file() else {}
    kept[summary["machine_class"] if "machine_class" in summary else "?"] = record(summary)
    text = json.dumps(kept, indent=1, sort_keys=True) + "\n"
    atomic_write(kept_file, lambda tmp: Path(tmp).write_text(text))
    changed = [Path(kept_file)]
    for path in map(Path, paths):
        text = path.read_text()
        new = MARKERS.sub(lambda m: m.group(1) + timings_table(kept) + m.group(3), text)
        if new != text:
            atomic_write(path, lambda tmp, new=new: Path(tmp).write_text(new))
            changed.append(path)
    return changed


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m atlasnet_lib.paper.notebook.timings",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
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
