"""Checkpoints: written atomically, read with ``weights_only=True``, checked against the expected config.

A checkpoint is a plain dict of tensors and Python scalars/lists/strings -- nothing that needs unpickling of
arbitrary classes -- so ``torch.load(..., weights_only=True)`` reads it and a hostile file cannot run code.
"""

from __future__ import annotations

import os
import pickle
import tempfile
import zipfile
from pathlib import Path

import torch

from .config import AtlasNetConfig

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint", "config_differences", "export_weights",
           "laptop_checkpoint"]

FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, truncated, not ours, or from another config."""


def save_checkpoint(path: str | os.PathLike, state: dict) -> Path:
    """Write ``state`` to ``path`` via a temp file in the same folder + rename: a crash mid-write leaves the
    previous checkpoint intact, never a half-written one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save({"format_version": FORMAT_VERSION, **state}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def config_differences(saved: dict, expected: AtlasNetConfig) -> dict[str, tuple]:
    """Fields whose values differ: {name: (in checkpoint, expected)}; training-schedule fields included."""
    want = expected.to_dict()
    diffs = {}
    for name in sorted(set(saved) | set(want)):
        a, b = saved.get(name), want.get(name)
        if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
            a, b = list(a), list(b)
        if a != b:
            diffs[name] = (saved.get(name), want.get(name))
    return diffs


MODEL_FIELDS = ("model", "encoder", "template", "n_patches", "latent_dim", "latent_injection", "decoder_widths",
                "batch_norm", "encoder_batch_norm", "activation", "output_activation", "encoder_widths",
                "baseline_widths", "predict_normals", "n_points", "resnet_width", "template_mesh", "template_residual",
                "image_size")


def load_checkpoint(path: str | os.PathLike, expected: AtlasNetConfig | None = None,
                    fields: tuple[str, ...] = MODEL_FIELDS, map_location: str | torch.device = "cpu") -> dict:
    """Read a checkpoint safely. With ``expected``, the saved config must agree on ``fields`` (by default the
    fields that define the network); a mismatch names every differing field."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path}: checkpoint file is empty")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        # weights_only refuses anything but tensors and plain containers: a file that needs more is not ours.
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: refused to load (not a plain weights file; weights_only=True): "
                              f"{first}") from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: truncated or corrupted checkpoint ({first})") from None
    if not isinstance(state, dict) or "config" not in state or "model" not in state:
        raise CheckpointError(f"{path}: not an atlasnet_lib checkpoint (no 'config' and 'model' entries)")
    if expected is not None:
        diffs = {k: v for k, v in config_differences(state["config"], expected).items() if k in fields}
        if diffs:
            listing = ", ".join(f"{k}: checkpoint {a!r} vs expected {b!r}" for k, (a, b) in diffs.items())
            raise CheckpointError(f"{path}: checkpoint is from another config ({listing})")
    return state


def export_weights(src: str | os.PathLike, dst: str | os.PathLike, **metadata) -> Path:
    """A release copy of a training checkpoint: weights, config and history, without the optimizer state
    (which would triple the size) -- enough for evaluation and inference, not for resuming."""
    state = load_checkpoint(src)
    keep = {k: state[k] for k in ("model", "config", "history", "epoch") if k in state}
    return save_checkpoint(dst, {**keep, "metadata": metadata})


# --------------------------------------------------------------------------------------------------------------
# The project's laptop checkpoints, as the notebooks use them
# --------------------------------------------------------------------------------------------------------------

REPO = Path(__file__).resolve().parents[1]
LAPTOP_DIR = REPO / "checkpoints" / "laptop"


def laptop_checkpoint(name: str, retrain: bool | None = None) -> Path:
    """Path of the project's laptop checkpoint ``name`` (``checkpoints/laptop/<name>.pt``), or -- with
    ``retrain=True`` (default: ``ATLASNET_RETRAIN=1``) -- of a fresh run of the exact command recorded in its JSON.

    The notebooks' "load if present, else train" pattern: by default they read the committed weights; in retrain
    mode they re-run ``python -m atlasnet_lib train ...`` into ``runs/<name>/`` (resumable, so an interrupted
    notebook picks up where it stopped; an already finished run returns at once) and use that checkpoint instead,
    leaving the committed files untouched.
    """
    import json
    import shlex
    import subprocess
    import sys

    from . import retrain_mode

    path = LAPTOP_DIR / f"{name}.pt"
    record_path = path.with_suffix(".json")
    if not record_path.is_file():
        raise FileNotFoundError(f"{record_path}: no such laptop checkpoint record; known: "
                                f"{sorted(p.stem for p in LAPTOP_DIR.glob('*.json'))}")
    if not (retrain_mode() if retrain is None else retrain):
        if not path.is_file():
            raise FileNotFoundError(f"{path}: missing; make it with python scripts/train_checkpoints.py {name}")
        return path
    args = shlex.split(json.loads(record_path.read_text())["command"])
    if args[:3] != ["python", "-m", "atlasnet_lib"] or "--out" not in args:
        raise CheckpointError(f"{record_path}: unexpected recorded command {args!r}")
    out = REPO / args[args.index("--out") + 1]
    for i, arg in enumerate(args):  # e.g. single view's --decoder-from: use the retrained auto-encoder too
        dep = Path(arg)
        if dep.parent == Path("checkpoints/laptop") and dep.suffix == ".pt":
            args[i] = str(laptop_checkpoint(dep.stem, retrain=True))
    print(f"retraining {name}: {shlex.join(args)}", flush=True)
    subprocess.run([sys.executable, *args[1:]], cwd=REPO, check=True)
    return out / "checkpoint.pt"
