"""Expensive results kept the way checkpoints are: committed, keyed by what they depend on, reused when it matches.

Table 1 with Metro, Poisson and the refined rows takes minutes on a laptop; a reader stepping through a notebook
should not wait for it each time. :func:`keep` reads a result back from ``<folder>/<name>.json`` when its key --
a digest of everything the result depends on -- is the one recorded there, and otherwise computes it and writes
it (atomically, with the command that recomputes it and the CPU time it took)::

    kept = keep("table1", lambda: table1(budget, root), depends={"checkpoints": paths, "data": test_set,
                "budget": budget, "code": [reproduce, metrics]}, command="python -m atlasnet_lib.paper results table1")
    kept.value, kept.note

What a key covers (:func:`digest`): a file's bytes (a checkpoint), a dataset's sources (the mesh files it
samples, or the body model and its settings) with the data code, a budget's fields, and the *code* of the modules
that compute -- their syntax tree without docstrings, so editing prose keeps a result while editing code forces it
anew -- plus the versions of the numeric libraries. Arrays in a result go to a compressed ``<name>.npz`` beside
the JSON. ``ATLASNET_RECOMPUTE=1`` (or a comma-separated list of names) recomputes regardless; quick mode
computes always and keeps nothing, so CI runs the computing path.
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import importlib.metadata
import inspect
import io
import json
import os
import resource
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .. import data
from ..checkout import REPO, in_checkout
from ..data.paths import cache_root
from ..files import atomic_write
from ..precision import PRECISION_ENV, describe_precision, resolve

__all__ = ["Kept", "keep", "digest", "code_digest", "results_root", "recompute_requested", "LIBRARIES"]

# the libraries whose numerics a kept result may depend on: another version means another key
LIBRARIES = ("torch", "numpy", "scipy", "trimesh", "pymeshlab", "libigl", "xatlas")


@dataclasses.dataclass(frozen=True)
class Kept:
    """A result and where it came from: ``read_back`` (from ``path``) or computed now."""

    name: str
    value: Any
    read_back: bool
    path: Path | None
    command: str
    cpu_seconds: float
    why: str = ""  # why it was computed: nothing kept yet, which inputs changed, forced, quick mode
    precision: str = ""  # the precision its networks ran at ("fp32", "bf16"); "" in a record that does not say

    @property
    def note(self) -> str:
        """One line for a notebook: read back or computed (at which precision), and how to recompute."""
        minutes = f"{self.cpu_seconds / 60:.1f} CPU-minutes"
        at = f" in {describe_precision(self.precision)}" if self.precision else ""
        if self.read_back:
            return (
                f"({self.name}: read back from {self.path.parent.name}/{self.path.name}, computed{at} by "
                f"`{self.command}` in {minutes}; ATLASNET_RECOMPUTE={self.name} computes it anew)"
            )
        kept = f"kept in {self.path.parent.name}/{self.path.name}" if self.path else "not kept"
        return f"({self.name}: computed now{at} in {minutes} ({self.why}), {kept})"


def results_root() -> Path:
    """``$ATLASNET_RESULTS``, else the clone's ``results/`` folder, else ``$ATLASNET_CACHE/results``."""
    if os.environ.get("ATLASNET_RESULTS"):
        return Path(os.environ["ATLASNET_RESULTS"])
    return REPO / "results" if in_checkout() else cache_root() / "results"


def recompute_requested(name: str) -> bool:
    """True when ``$ATLASNET_RECOMPUTE`` is ``1``/``all`` or lists ``name`` (comma-separated)."""
    wanted = {w.strip() for w in os.environ.get("ATLASNET_RECOMPUTE", "").split(",") if w.strip()}
    return bool(wanted & {"1", "all", name})


def keep(
    name: str,
    compute: Callable[[], Any],
    *,
    depends: dict[str, Any],
    command: str,
    folder: str | os.PathLike | None = None,
    quick: bool = False,
    force: bool | None = None,
) -> Kept:
    """``compute()``'s value, read back from ``folder/<name>.json`` when the digest of ``depends`` matches the one
    recorded there, else computed and kept there. ``quick``: compute and keep nothing (smaller budgets are not
    worth keeping, and CI must run the computing path). ``force`` (default: :func:`recompute_requested`).

    The precision the networks run at (:func:`atlasnet_lib.precision.resolve` on the CPU) is recorded beside the
    value, not in its key: a run at another precision reads the kept value back, and its note says at which
    precision it was computed."""
    if not name.replace("_", "").isalnum():
        raise ValueError(f"keep: a result's name is a file name of letters, digits and '_', got {name!r}")
    force = recompute_requested(name) if force is None else force
    path = Path(folder if folder is not None else results_root()) / f"{name}.json"
    parts = {part: digest(obj) for part, obj in depends.items()}
    parts.setdefault("libraries", digest(library_versions()))
    key = digest(parts)
    record = None if quick else _read(path)
    if record is not None and record.get("key") == key and not force:
        return Kept(
            name,
            _decode(record["value"], path),
            True,
            path,
            record["command"],
            record["cpu_seconds"],
            precision=record.get("precision", ""),
        )
    why = _why(record, parts, quick, force)
    used = resolve()
    if os.environ.get(PRECISION_ENV, "").strip():  # the command as it ran, its precision included
        command = f"{PRECISION_ENV}={os.environ[PRECISION_ENV].strip()} {command}"
    started = _cpu_seconds()
    value = compute()
    cpu = round(_cpu_seconds() - started, 1)
    if quick:
        return Kept(name, value, False, None, command, cpu, why, used)
    _write(
        path,
        {
            "name": name,
            "command": command,
            "key": key,
            "parts": parts,
            "inputs": {part: _describe(obj) for part, obj in depends.items() if part != "code"},
            "cpu_seconds": cpu,
            "torch_threads": _threads(),
            "precision": used,
            "value": value,
        },
    )
    return Kept(name, _decode(_read(path)["value"], path), False, path, command, cpu, why, used)


def _why(record: dict | None, parts: dict, quick: bool, force: bool) -> str:
    if quick:
        return "quick mode"
    if record is None:
        return "nothing kept yet"
    if force:
        return "recompute asked"
    changed = [p for p in parts if (record.get("parts") or {}).get(p) != parts[p]]
    return f"its {' and '.join(changed) or 'key'} changed" if changed else "its key changed"


def _cpu_seconds() -> float:
    """CPU seconds of this process and of the child processes it has waited for (e.g. a finished process pool's
    workers): what a computation cost, wherever it ran."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def _threads() -> int:
    return torch.get_num_threads()


def _describe(obj):
    """What a reader of the record needs to know an input by: file names, a dataset's class, split and size,
    a budget's fields."""
    if isinstance(obj, dict):
        return {str(k): _describe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_describe(v) for v in obj]
    if isinstance(obj, Path):
        return obj.name
    if hasattr(obj, "records") and hasattr(obj, "split"):
        return f"{type(obj).__name__}, {obj.split} split, {len(obj)} items of {obj.n_points} points"
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    return type(obj).__name__


def _read(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
        record["command"], record["cpu_seconds"], record["value"]  # noqa: B018 -- the fields a record must have
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a kept result ({err}); delete it to compute it anew") from None
    return record


def _write(path: Path, record: dict) -> None:
    """The JSON (arrays replaced by references) and, when there are arrays, the ``.npz`` beside it -- the
    arrays first, so a JSON on disk never names arrays that are not there."""
    arrays: dict[str, np.ndarray] = {}
    record = dict(record, value=_encode(record["value"], arrays))
    npz = path.with_suffix(".npz")
    if arrays:
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        atomic_write(npz, lambda tmp: Path(tmp).write_bytes(buffer.getvalue()))
    elif npz.exists():
        npz.unlink()
    text = json.dumps(record, indent=1) + "\n"
    atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def _encode(value, arrays: dict):
    """JSON-ready: dicts (string keys), lists, tuples (as lists), numbers, strings, None; arrays by reference."""
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise TypeError(f"keep: a kept dict needs string keys, got {[k for k in value if not isinstance(k, str)]}")
        return {k: _encode(v, arrays) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_encode(v, arrays) for v in value]
    if hasattr(value, "detach"):  # a torch tensor
        value = value.detach().cpu().numpy()
    if isinstance(value, np.ndarray):
        ref = f"a{len(arrays)}"
        arrays[ref] = value
        return {"__array__": ref}
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise TypeError(
        f"keep: cannot keep a {type(value).__name__} ({value!r:.60}); keep numbers, strings, lists, dicts and arrays"
    )


def _decode(value, path: Path):
    arrays = None

    def walk(v):
        nonlocal arrays
        if isinstance(v, dict):
            if set(v) == {"__array__"}:
                if arrays is None:
                    npz = path.with_suffix(".npz")
                    if not npz.is_file():
                        raise FileNotFoundError(
                            f"{path}: its arrays file {npz.name} is missing; delete {path.name} to compute it anew"
                        )
                    with np.load(npz) as data:
                        arrays = dict(data)
                return arrays[v["__array__"]]
            return {k: walk(x) for k, x in v.items()}
        if isinstance(v, list):
            return [walk(x) for x in v]
        return v

    return walk(value)


def digest(obj) -> str:
    """A hex digest of what ``obj`` holds: see the module docstring. Dicts, lists and tuples digest their items
    (dicts with their keys, in key order); an unsupported type is an error rather than a key that misses it."""
    h = hashlib.sha256()
    _feed(h, obj)
    return h.hexdigest()[:32]


def _feed(h, obj) -> None:
    if isinstance(obj, dict):
        for k in sorted(obj, key=str):
            h.update(f"<{k}>".encode())
            _feed(h, obj[k])
    elif isinstance(obj, list | tuple):
        h.update(f"[{len(obj)}".encode())
        for item in obj:
            _feed(h, item)
    elif isinstance(obj, Path):
        h.update(_file_digest(obj).encode())
    elif isinstance(obj, types.ModuleType | types.FunctionType | type):
        h.update(code_digest(obj).encode())
    elif hasattr(obj, "detach") or isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj.detach().cpu().numpy() if hasattr(obj, "detach") else obj)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    elif hasattr(obj, "records") and hasattr(obj, "split"):  # an atlasnet_lib dataset
        _feed(h, dataset_sources(obj))
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        _feed(h, {"__class__": type(obj).__name__, **dataclasses.asdict(obj)})
    elif obj is None or isinstance(obj, bool | int | float | str):
        h.update(repr(obj).encode())
    else:
        raise TypeError(f"digest: no rule for a {type(obj).__name__}; give its files, arrays or settings")


def _file_digest(path: Path) -> str:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: a kept result depends on this file, and it is missing")
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def code_digest(obj) -> str:
    """The digest of a module's, class's or function's code: its syntax tree with docstrings removed (comments
    are not in the tree), so a reworded docstring keeps the digest and any change to what runs does not."""
    tree = ast.parse(inspect.getsource(obj))
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return hashlib.sha256(ast.dump(tree).encode()).hexdigest()


def dataset_sources(dataset) -> dict:
    """What a dataset's items are made from, stable across machines: each record's source file (its mesh, or its
    cloud when it has no mesh), the pose the CC0 manifest gives it, the split and sampling settings, the data code;
    for the anny bodies, the body model's version and the set's settings."""
    sources: dict[str, Any] = {
        "class": type(dataset).__name__,
        "split": dataset.split,
        "n_points": dataset.n_points,
        "normalization": dataset.normalization,
        "seed": dataset.seed,
        "augmentation": dataset.augmentation,
        "shape_mixing": dataset.shape_mixing,
        "code": [data.dataset, data.sampling, data.transforms, data.meshes, data.objects],
    }
    if hasattr(dataset, "body_ids"):  # the anny bodies: generated, not read
        sources.update(anny=importlib.metadata.version("anny"), body_ids=dataset.body_ids, code_humans=data.humans)
        return sources
    sources["records"] = [
        (r.name, r.category, Path(r.mesh or r.cloud), r.yaw_degrees, r.scale) for r in dataset.records
    ]
    return sources


def library_versions() -> dict[str, str]:
    """The versions of :data:`LIBRARIES` installed (absent ones as "-")."""
    versions = {}
    for name in LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "-"
    return versions
