"""Checkpoints: written atomically, read with ``weights_only=True``, checked against the expected config.

A checkpoint is a plain dict of tensors and Python scalars/lists/strings -- nothing that needs unpickling of
arbitrary classes -- so ``torch.load(..., weights_only=True)`` reads it and a hostile file cannot run code.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import zipfile
from pathlib import Path

import torch

from .config import AtlasNetConfig, NetworkConfig, UnknownFields, field_names
from .files import atomic_write
from .models import ShapeNetwork, build_model
from .record import NetworkRecord, frame_of

__all__ = [
    "CheckpointError",
    "save_checkpoint",
    "read_weights",
    "load_checkpoint",
    "load_network",
    "config_differences",
    "config_of",
    "MODEL_FIELDS",
    "export_weights",
    "network_record",
]

FORMAT_VERSION = 1
# torch.save(..., _use_new_zipfile_serialization=False) starts with pickle protocol 2 and torch's MAGIC_NUMBER
LEGACY_MAGIC = b"\x80\x02\x8a\x0a\x6c\xfc\x9c\x46\xf9\x20\x6a\xa8\x50\x19"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, truncated, not ours, or from another config."""


def save_checkpoint(path: str | os.PathLike, state: dict) -> Path:
    """Write ``state`` to ``path`` atomically: into a temp file in the same folder (``.{name}.XXXX.tmp``), flushed
    and fsynced, then renamed over ``path``, so an interrupted save leaves the previous checkpoint as it was. A folder
    that cannot take it (full disk, read-only, no permission, quota) raises ``checks.OutputError`` naming ``path``."""

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            torch.save({"format_version": FORMAT_VERSION, **state}, f)
            f.flush()
            os.fsync(f.fileno())

    return atomic_write(path, write, temp_suffix=".tmp")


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


# The fields that define the network: a checkpoint must agree on them to be resumed or loaded as another's weights.
MODEL_FIELDS = field_names(NetworkConfig)


def read_weights(path: str | os.PathLike, map_location: str | torch.device = "cpu"):
    """What a ``torch.save`` file holds, read with ``weights_only=True`` (tensors and plain containers only: a
    hostile file cannot run code) -- the package's one ``torch.load``. A file that is missing, empty, not a PyTorch
    file, damaged, or that pickles a Python object raises one :class:`CheckpointError` naming it and the problem."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path}: checkpoint file is empty")
    foreign = _not_torch(path)
    if foreign:
        raise CheckpointError(f"{path}: not a PyTorch checkpoint file ({foreign})")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        # weights_only refuses anything but tensors and plain containers: a file that needs more is not ours.
        found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", str(exc))
        if found:  # e.g. a whole pickled nn.Module; torch's advice to allowlist it is not ours to give
            raise CheckpointError(
                f"{path}: refused to load: it pickles a Python object ({found.group(1)}), not a "
                "plain state dict of tensors (read with weights_only=True)"
            ) from None
        raise CheckpointError(
            f"{path}: refused to load (not a plain weights file; weights_only=True): {_unpickler_reason(exc)}"
        ) from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: truncated or corrupted checkpoint ({_first_line(exc)})") from None
    except MemoryError:
        raise
    except Exception as exc:  # a pickle's garbage raises nearly anything in the unpickler (KeyError, struct.error...)
        kind = (
            type(exc).__name__
            if type(exc).__module__ == "builtins"
            else f"{type(exc).__module__}.{type(exc).__qualname__}"
        )
        raise CheckpointError(
            f"{path}: not a PyTorch checkpoint file (torch.load: {kind}: {_first_line(exc)})"
        ) from None
    return state


def load_checkpoint(
    path: str | os.PathLike,
    expected: AtlasNetConfig | None = None,
    fields: tuple[str, ...] = MODEL_FIELDS,
    map_location: str | torch.device = "cpu",
) -> dict:
    """Read a checkpoint safely (:func:`read_weights`) and check it against the expected config; returns its dict.

    Args:
        path: an atlasnet_lib checkpoint (a run's ``checkpoint.pt``, a shipped ``<name>.pt``).
        expected: the config the checkpoint must match; None checks nothing.
        fields: the config fields that must agree with ``expected``; by default ``MODEL_FIELDS``, the fields that
            define the network.
        map_location: where the tensors are loaded.

    Returns:
        The checkpoint's dict (``"model"`` state dict, ``"config"`` as a dict, ``"precision"`` always set -- see
        below -- and whatever else training stored: ``"history"``, ``"epoch"``, ``"metadata"``, ...).

    A file that is not an atlasnet_lib checkpoint, or a mismatch on ``fields`` (naming every differing field),
    raises :class:`CheckpointError`. A checkpoint without a ``"precision"`` entry trained at its config's
    precision, which fills the entry; if that was ``"bf16"``, its config is read as asking for ``"auto"`` (bf16 only
    where it is native), so resuming it never forces emulated bf16. The file itself is not changed.
    """
    path = Path(path)
    state = read_weights(path, map_location)
    if not isinstance(state, dict) or "config" not in state or "model" not in state:
        raise CheckpointError(f"{path}: not an atlasnet_lib checkpoint (no 'config' and 'model' entries)")
    _read_precision(state)
    if expected is not None:
        diffs = {k: v for k, v in config_differences(state["config"], expected).items() if k in fields}
        if diffs:
            listing = ", ".join(f"{k}: checkpoint {a!r} vs expected {b!r}" for k, (a, b) in diffs.items())
            raise CheckpointError(f"{path}: checkpoint is from another config ({listing})")
    return state


def config_of(state: dict, path: str | os.PathLike) -> AtlasNetConfig:
    """The :class:`AtlasNetConfig` of a checkpoint ``state`` read from ``path``; a field this version does not know
    (a file written by a newer atlasnet_lib) or a value it refuses is one :class:`CheckpointError` naming both."""
    try:
        return AtlasNetConfig.from_dict(state["config"])
    except UnknownFields as exc:
        raise CheckpointError(
            f"{path}: its config has field(s) {exc.names} that this version of atlasnet_lib does not know: "
            "the file was written by a newer version (read it with that version of atlasnet_lib)"
        ) from None
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: its config is not valid ({exc})") from None


def _read_precision(state: dict) -> None:
    """``state["precision"]``: the precision the checkpoint was trained with. A checkpoint without that entry
    trained at its config's precision; a "bf16" there is read as the request "auto" (bf16 where it is native,
    :mod:`atlasnet_lib.precision`), so resuming it never forces emulated bf16. The file is not changed."""
    config = state["config"]
    if "precision" not in state and isinstance(config, dict):
        state["precision"] = config.get("precision", "fp32")
        if config.get("precision") == "bf16":
            state["config"] = {**config, "precision": "auto"}


def load_network(path: str | os.PathLike, device: str | torch.device = "cpu") -> ShapeNetwork:
    """The network a checkpoint of the project holds (a shipped ``<name>.pt``, a run's ``checkpoint.pt``), in eval
    mode on ``device``, its :class:`~atlasnet_lib.record.NetworkRecord` filled (:func:`network_record`). Users load
    through :func:`atlasnet_lib.load`, which reads official AtlasNet runs too."""
    state = load_checkpoint(path, map_location=device)
    cfg = config_of(state, path)
    weights = state["model"]
    template = (weights["template_V"], weights["template_F"]) if "template_V" in weights else None
    model = build_model(cfg, template).to(device)
    try:
        model.load_state_dict(weights)
    except RuntimeError as exc:
        raise CheckpointError(
            f"{path}: weights do not fit the config stored with them ({str(exc).splitlines()[0]})"
        ) from None
    model.record = network_record(state, path)
    return model.eval()


def network_record(state: dict, path: str | os.PathLike) -> NetworkRecord:
    """The :class:`~atlasnet_lib.record.NetworkRecord` of the checkpoint ``state`` read from ``path``: its
    ``record`` entry, else one made from its ``metadata`` (``data_spec``, ``categories``) and its precision
    (:func:`load_checkpoint`); and, for a shipped network, the JSON record beside it (``<name>.json``: how it was
    made, its categories). The file is not changed."""
    path = Path(path)
    stored = state.get("record")
    if isinstance(stored, dict):
        record = NetworkRecord.from_dict(stored)
    else:
        meta = state.get("metadata") or {}
        config = state["config"]
        record = NetworkRecord(
            data=meta.get("data_spec"),
            categories=meta.get("categories"),
            frame=frame_of(meta.get("data_spec"), config.get("template_mesh", "")),
            precision=state.get("precision"),
        )
    beside = path.with_suffix(".json")
    if not record.training and beside.is_file():
        try:
            shipped = json.loads(beside.read_text())
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"{beside}: the record beside {path.name} is not readable JSON ({exc})") from None
        record.training = shipped
        record.categories = record.categories or shipped.get("categories")
        record.name = record.name or shipped.get("name", "")
    record.name = record.name or path.stem
    record.checkpoint = str(path)
    return record


def _first_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _unpickler_reason(exc: Exception) -> str:
    """What the weights-only unpickler refused ("Unsupported global: GLOBAL ...", "Unsupported operand 103"): torch
    puts it after ``WeightsUnpickler error:``, below a paragraph of advice the same for every file."""
    text = str(exc)
    _, found, rest = text.partition("WeightsUnpickler error:")
    reason = rest.strip().splitlines()[:1] if found else []
    return reason[0].strip() if reason else _first_line(exc)


def _not_torch(path: Path) -> str | None:
    """What ``path`` holds when its first bytes show it cannot be a ``torch.save`` file, else None. torch.save
    writes a zip archive with ``<name>/data.pkl`` (since PyTorch 1.6) or, in the legacy format, a pickle (first
    byte 0x80, the protocol opcode); anything else would reach the unpickler, which answers text with
    ``KeyError: 101`` and the like."""
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read: {(exc.strerror or str(exc)).lower()}") from None
    if head.startswith(b"PK"):
        try:
            with zipfile.ZipFile(path) as archive:
                names = archive.namelist()
        except (zipfile.BadZipFile, OSError, ValueError):
            return None  # torch.load reports the damage
        if any(name.endswith("/data.pkl") for name in names):
            return None
        if not names:
            return "an empty zip archive"
        return (
            f"a zip archive without PyTorch's data.pkl: {len(names)} entr{'y' if len(names) == 1 else 'ies'}, "
            f"the first {names[0]!r}"
        )
    if head.startswith(b"\x80"):  # pickle's PROTO opcode: torch.save's legacy format starts with its magic number
        return None if head.startswith(LEGACY_MAGIC) else "pickle data without torch.save's magic number"
    if head.startswith(b"\x93NUMPY"):
        return "a NumPy .npy array"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as exc:  # 64 bytes may end inside a character
        text = head[: exc.start].decode("utf-8") if exc.start >= len(head) - 3 else None
    if text is not None:
        text = text.lstrip("\ufeff")
    if text is not None and all(c.isprintable() or c.isspace() for c in text):
        kind = "a JSON file" if text.lstrip()[:1] in ("{", "[") else "a text file"
        first = text.strip().splitlines()[:1]
        return f"{kind}, starting {first[0][:40]!r}" if first else f"{kind} of blanks"
    return f"binary data starting {head[:8].hex(' ')}"


def export_weights(src: str | os.PathLike, dst: str | os.PathLike, **metadata) -> Path:
    """A release copy of a training checkpoint: weights, config and history, without the optimizer state; returns
    the path written.

    Adam keeps two moment tensors per weight, so the optimizer state is twice the size of the weights; the copy is
    enough for evaluation and inference, not for resuming.

    Args:
        src: the training checkpoint (e.g. a run's ``checkpoint.pt``).
        dst: the file to write (atomically, as :func:`save_checkpoint`).
        **metadata: plain values stored as the copy's ``metadata`` entry (replacing the run's).
    """
    state = load_checkpoint(src)
    keep = {k: state[k] for k in ("model", "config", "history", "epoch", "record", "precision") if k in state}
    return save_checkpoint(dst, {**keep, "metadata": metadata})
