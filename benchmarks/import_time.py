"""How long ``import atlasnet_lib`` takes in a fresh interpreter (what every notebook and command pays first).

    python benchmarks/import_time.py [--repeats 7] [--tree DIR ...]

Each repeat starts a new Python that imports the package and reports ``-X importtime``'s cumulative figure for it;
the median of the repeats is printed per tree (default: this clone; ``--tree`` another checkout of the project, e.g.
an older commit in a ``git worktree``, to compare the two in one run, alternating). Last line: JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path


def import_seconds(tree: Path) -> float:
    """Seconds of ``import atlasnet_lib`` (cumulative, from ``-X importtime``) in a fresh interpreter in ``tree``;
    exits naming the tree when the package imported is not ``tree``'s own (an installed copy would be measured)."""
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", "import atlasnet_lib; print(atlasnet_lib.__file__)"],
        cwd=tree,
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: import atlasnet_lib failed:\n{proc.stderr[-2000:]}")
    imported = Path(proc.stdout.strip().splitlines()[-1]).resolve()
    if imported != (tree / "atlasnet_lib" / "__init__.py").resolve():
        raise SystemExit(f"{tree}: the atlasnet_lib imported there is {imported}, not the tree's own")
    last = [line for line in proc.stderr.splitlines() if line.rstrip().endswith("| atlasnet_lib")][-1]
    return int(last.split("|")[1]) / 1e6


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--tree", type=Path, action="append", default=[], help="another checkout to measure beside this one")
    a = p.parse_args(argv)
    trees = [Path(__file__).resolve().parents[1], *(t.resolve() for t in a.tree)]
    for t in trees:
        if not (t / "atlasnet_lib" / "__init__.py").is_file():
            raise SystemExit(f"--tree {t}: no atlasnet_lib/ there (give the root of a checkout of the project)")
    times = {str(t): [] for t in trees}
    for _ in range(a.repeats):
        for t in trees:  # alternating, so a change in the machine's load falls on every tree alike
            times[str(t)].append(import_seconds(t))
    out = {t: round(statistics.median(s), 3) for t, s in times.items()}
    for t, s in out.items():
        print(f"{t}: median {s:.3f} s over {a.repeats} imports")
    print(json.dumps({"median_seconds": out, "repeats": a.repeats}))
    return out


if __name__ == "__main__":
    main()
