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

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint", "config_differences", "export_weights"]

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
    defaults = AtlasNetConfig().to_dict()  # a field newer than the checkpoint reads as its default, as in from_dict
    diffs = {}
    for name in sorted(set(saved) | set(want)):
        a, b = saved.get(name, defaults.get(name)), want.get(name)
        if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
            a, b = list(a), list(b)
        if a != b:
            diffs[name] = (a, b)
    return diffs


MODEL_FIELDS = ("model", "encoder", "template", "n_patches", "latent_dim", "latent_injection", "decoder_widths",
                "batch_norm", "encoder_batch_norm", "encoder_fc_norm", "activation", "output_activation", "encoder_widths",
                "encoder_pool_dim", "baseline_widths", "predict_normals", "n_points", "resnet_width", "resnet_norm",
                "template_mesh", "template_residual", "image_size")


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

