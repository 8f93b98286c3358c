"""Run every shipped checkpoint's recorded training command for a few steps and print (or save) the histories.

    python scripts/training_history.py [--steps 50] [--out FILE] [--compare FILE] [NAME ...]

Each command is read from ``checkpoints/laptop/<name>.json`` and run as recorded, with ``--set steps=N``,
``--eval-every 1`` (so the evaluations are compared too) and a temporary ``--out``; float32 is forced, so on one
machine the histories depend on the code and the seed only (another CPU model may differ in the last digits).
``--out`` saves them as JSON; ``--compare`` runs them again and says, per command, whether every number of the
history is identical to the saved one (what a refactoring must keep). Time fields (``seconds``, ``cpu_seconds``) are
left out: they measure the machine, not the code. The single-view commands render their warped and mixed variants
into the cache the first time.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

from atlasnet_lib.checkout import LAPTOP_DIR, repo_root

TIMINGS = {"seconds", "cpu_seconds", "epoch_seconds", "eval_seconds", "wall_seconds"}


def recorded_commands(names: list[str]) -> dict[str, list[str]]:
    """name -> the recorded command's arguments after ``python -m atlasnet_lib``."""
    out = {}
    for path in sorted(LAPTOP_DIR.glob("*.json")):
        if names and path.stem not in names:
            continue
        words = shlex.split(json.loads(path.read_text())["command"])
        if words[:3] != ["python", "-m", "atlasnet_lib"]:
            raise SystemExit(f"{path}: the recorded command does not start with 'python -m atlasnet_lib'")
        out[path.stem] = words[3:]
    missing = sorted(set(names) - set(out))
    if missing:
        raise SystemExit(f"no recorded command for {missing} in {LAPTOP_DIR}")
    return out


def short_run(args: list[str], steps: int, out: Path) -> list[dict]:
    """The history of ``args`` run for ``steps`` steps into ``out``, timings removed."""
    words = list(args)
    if "--out" not in words:
        raise SystemExit(f"the recorded command has no --out: {' '.join(args)}")
    words[words.index("--out") + 1] = str(out)
    words += ["--set", f"steps={steps}", "--eval-every", "1", "--quiet"]
    env = {**os.environ, "ATLASNET_PRECISION": "fp32"}
    proc = subprocess.run(
        [sys.executable, "-m", "atlasnet_lib", *words], cwd=repo_root(), env=env, capture_output=True, text=True
    )
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(words)} failed:\n{proc.stderr[-3000:]}")
    history = json.loads((out / "history.json").read_text())
    return [{k: v for k, v in row.items() if k not in TIMINGS} for row in history]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("names", nargs="*")
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--out", type=Path, help="save the histories here (JSON)")
    p.add_argument("--compare", type=Path, help="compare with histories saved by --out")
    a = p.parse_args(argv)
    saved = json.loads(a.compare.read_text()) if a.compare else None
    if saved is not None:
        saved = {
            name: [{k: v for k, v in row.items() if k not in TIMINGS} for row in rows] for name, rows in saved.items()
        }
    histories, differ = {}, []
    with tempfile.TemporaryDirectory() as tmp:
        for name, args in recorded_commands(a.names).items():
            histories[name] = short_run(args, a.steps, Path(tmp) / name)
            last = histories[name][-1]
            line = f"{name:24s} {len(histories[name])} rows, last: " + ", ".join(
                f"{k}={v:.6g}" for k, v in last.items() if isinstance(v, float)
            )
            if saved is not None:
                same = saved.get(name) == histories[name]
                differ += [] if same else [name]
                line += "  identical" if same else f"  not in {a.compare}" if name not in saved else "  DIFFERENT"
            print(line, flush=True)
    if a.out:
        a.out.write_text(json.dumps(histories, indent=1))
    if saved is not None:
        print(
            f"{len(histories) - len(differ)} of {len(histories)} histories identical"
            + (f"; differ: {differ}" if differ else "")
        )
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
