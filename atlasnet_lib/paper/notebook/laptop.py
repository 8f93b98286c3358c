"""The project's laptop checkpoints as the notebooks use them: the committed weights, or a retraining by exactly
the command recorded beside them.

``checkpoints/laptop/<name>.pt`` holds the weights and ``<name>.json`` how they were made
(``scripts/train_checkpoints.py``), among it the exact ``python -m atlasnet_lib train ...`` command. The notebooks'
"load if present, else train": by default they read the committed weights; in retrain mode (``ATLASNET_RETRAIN=1``)
they re-run the recorded command into ``runs/<name>/`` (resumable, so an interrupted notebook picks up where it
stopped; an already finished run returns at once) and use that checkpoint, leaving the committed files untouched.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from ...checkout import LAPTOP_DIR, repo_root
from ...checkpoints import CheckpointError
from .modes import retrain_mode

__all__ = ["laptop_record", "laptop_checkpoint", "retrain_checkpoint", "checkpoint_root"]


def laptop_record(name: str) -> dict:
    """The JSON record of laptop checkpoint ``name``: its command, commit, steps, CPU minutes, final metrics."""
    path = LAPTOP_DIR / f"{name}.json"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no such laptop checkpoint record; known: {sorted(p.stem for p in LAPTOP_DIR.glob('*.json'))}"
        )
    return json.loads(path.read_text())


def _recorded_command(name: str) -> list[str]:
    # shlex, not str.split: a recorded argument may be quoted (a path with a space, a comma list)
    args = shlex.split(laptop_record(name)["command"])
    if args[:4] != ["python", "-m", "atlasnet_lib", "train"] or "--out" not in args:
        raise CheckpointError(f"{LAPTOP_DIR / name}.json: unexpected recorded command {args!r}")
    return args


def retrain_checkpoint(name: str, data: str | None = None, out: str | os.PathLike | None = None) -> Path:
    """Run the command recorded for laptop checkpoint ``name`` and return the checkpoint it writes.

    It runs from the clone's root, as it was recorded, so the recorded ``--out runs/<name>`` lands in the clone's
    ``runs/``. ``data``: another ``--data`` spec (e.g. ``faust:DIR``, the same recipe on other shapes); ``out``:
    another run folder. A committed checkpoint the command reads (single view's ``--decoder-from``) is retrained
    first, so a retrained network never stands on committed weights.
    """
    args = _recorded_command(name)
    root = repo_root()
    if data is not None:
        if "--data" not in args:
            raise CheckpointError(f"{LAPTOP_DIR / name}.json: the recorded command has no --data to replace")
        args[args.index("--data") + 1] = data
    if out is not None:
        args[args.index("--out") + 1] = str(Path(out).resolve())
    run = root / args[args.index("--out") + 1]
    for i, arg in enumerate(args):
        dep = root / arg  # the recorded paths are relative to the clone's root
        if dep.suffix == ".pt" and dep.parent == LAPTOP_DIR:
            args[i] = str(retrain_checkpoint(dep.stem))
    print(f"retraining {name}: {shlex.join(args)}", flush=True)
    subprocess.run([sys.executable, *args[1:]], cwd=root, check=True)
    return run / "checkpoint.pt"


def laptop_checkpoint(name: str, retrain: bool | None = None) -> Path:
    """Path of laptop checkpoint ``name`` (``checkpoints/laptop/<name>.pt``), or -- with ``retrain=True``
    (default: ``ATLASNET_RETRAIN=1``) -- of a fresh run of its recorded command (:func:`retrain_checkpoint`).
    Usable as ``checkpoints=`` of the tables in :mod:`atlasnet_lib.paper.reproduce`."""
    laptop_record(name)  # an unknown name fails here, listing the known ones
    if retrain_mode() if retrain is None else retrain:
        return retrain_checkpoint(name)
    path = LAPTOP_DIR / f"{name}.pt"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing; make it with python scripts/train_checkpoints.py {name}")
    return path


def checkpoint_root(*names: str, retrain: bool | None = None) -> Path:
    """The folder to hand :func:`atlasnet_lib.pretrained` as ``root`` for the networks ``names``: the committed
    ``checkpoints/laptop``, or -- with ``retrain=True`` (default: ``ATLASNET_RETRAIN=1``) -- ``runs/retrained``,
    filled with a fresh run of each one's recorded command (:func:`retrain_checkpoint`; an already finished run
    returns at once) and its record, under the same names."""
    for name in names:
        laptop_record(name)  # an unknown name fails here, listing the known ones
    if not (retrain_mode() if retrain is None else retrain):
        return LAPTOP_DIR
    folder = repo_root() / "runs" / "retrained"
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        run = retrain_checkpoint(name)
        for src, dst in ((run, folder / f"{name}.pt"), (LAPTOP_DIR / f"{name}.json", folder / f"{name}.json")):
            tmp = dst.with_name(f".{dst.name}.tmp")
            shutil.copyfile(src, tmp)
            os.replace(tmp, dst)
    return folder
