"""Input checks shared by the library, and the one error type they raise.

Every function here takes the input as numpy, torch (any device) or nested lists, returns plain numpy arrays
(``V`` float64 [n, 3], ``F`` int64 [m, 3], as in libigl) and otherwise raises ``InputError`` with a message that
starts with ``name`` -- what was checked and where, e.g. ``"chair.obj: V"`` or ``"metro_distance: mesh 1: V"`` --
and says what is wrong: the shape it got, how many rows are NaN or Inf and the first of them, the face index out
of range.

``InputError`` is a ``ValueError``, so ``except ValueError`` keeps catching it. The command line reports it as a
usage error (one line, exit code 2); any other exception there is a bug and keeps its traceback. Two of its kinds
come from the machine rather than the data: ``OutputError`` (an output that cannot be written: full disk, read-only
file system, no permission) and :func:`affordable`'s refusal of a request larger than the memory.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["InputError", "OutputError", "points", "normals", "faces", "mesh", "affordable", "camera_view"]


class InputError(ValueError):
    """Input that cannot be used -- a user's file, an array given to a library function, a command-line option.

    The message names the input (a file, or the function and argument) and the problem."""


class OutputError(InputError):
    """An output file that cannot be written where it was asked for -- no space left, a read-only file system, no
    permission, a quota -- e.g. ``"out/x.ply: cannot write: no space left on device"``. The user fixes it by
    choosing another place (or freeing space), so it is reported like bad input; the ``OSError`` is its cause."""


def _numpy(x, name: str) -> np.ndarray:
    """``x`` as a numpy array, values unchanged (a torch tensor is detached and copied to the CPU)."""
    if hasattr(x, "detach") and hasattr(x, "cpu"):  # a torch.Tensor, without importing torch here
        x = x.detach().cpu().numpy()
    try:
        return np.asarray(x)
    except ValueError as exc:  # ragged nested lists
        raise InputError(f"{name} is not an array: {exc}") from None


def _shape(arr: np.ndarray) -> str:
    return "[" + ", ".join(str(n) for n in arr.shape) + "]"


def points(
    x, name: str = "points", dims: int = 3, min_count: int = 1, batch: bool = False, extra_columns: bool = False
) -> np.ndarray:
    """``x`` as a finite float64 array of points [N, dims], else ``InputError``.

    Args:
        x: points [N, dims] as numpy (integer or float), torch (any device) or nested lists.
        name: what is checked and where, the start of every message (e.g. ``"chair.obj: V"``).
        dims: coordinates per point.
        min_count: the fewest points accepted (per item with ``batch``).
        batch: accept a batch [B, N, dims] too, returned as such.
        extra_columns: accept [N, dims + k] and keep only the first ``dims`` columns (e.g. the positions of an
            [N, 6] file of points and normals).

    Returns:
        float64 [N, dims] (or [B, N, dims]), values unchanged.

    The ``InputError`` says what is wrong: the shape it got, a dtype that holds no numbers, too few points, or how
    many points are NaN or Inf and the first of them."""
    arr = _numpy(x, name)
    wanted = f"[N, {dims}]" + (f" or [B, N, {dims}]" if batch else "")
    if extra_columns:
        wanted += " (further columns, e.g. normals, are ignored)"
    columns_ok = arr.ndim > 0 and (arr.shape[-1] >= dims if extra_columns else arr.shape[-1] == dims)
    if arr.ndim not in ((2, 3) if batch else (2,)) or not columns_ok:
        raise InputError(f"{name} must be {wanted}, got {_shape(arr)}")
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise InputError(f"{name} must hold numbers, got dtype {arr.dtype}")
    arr = np.asarray(arr[..., :dims] if arr.shape[-1] > dims else arr, dtype=np.float64)
    if arr.shape[-2] < min_count:
        raise InputError(f"{name} has too few points ({arr.shape[-2]}), need at least {min_count} points")
    bad = ~np.isfinite(arr).all(-1)
    if bad.any():
        first = np.argwhere(bad)[0]
        where = f"point {first[-1]}" + (f" of item {first[0]}" if arr.ndim == 3 else "")
        raise InputError(
            f"{name} has {int(bad.sum())} of {bad.size} points non-finite (NaN or Inf); the first is {where}"
        )
    return arr


def normals(x, n: int, name: str = "normals") -> np.ndarray:
    """``x`` as ``n`` unit normals: float64 [n, 3], each divided by its length.

    Args:
        x: normals [n, 3] of any nonzero length, as numpy, torch or nested lists. Lengths are discarded (the Points
            baseline outputs normals of length 0.1, paper section 5).
        n: the number of points they belong to.
        name: what is checked, the start of every message.

    ``InputError`` for a wrong shape or count, NaN/Inf, or a zero-length normal (it has no orientation)."""
    arr = points(x, name)
    if len(arr) != n:
        raise InputError(f"{name}: {len(arr)} normals for {n} points")
    length = np.linalg.norm(arr, axis=1, keepdims=True)
    zero = length[:, 0] < 1e-12
    if zero.any():
        raise InputError(
            f"{name}: {int(zero.sum())} zero-length normal(s) have no orientation; the first is "
            f"normal {int(np.argmax(zero))}"
        )
    return arr / length


def faces(x, n_vertices: int, name: str = "F", allow_empty: bool = False) -> np.ndarray:
    """``x`` as int64 triangles [m, 3] indexing ``n_vertices`` vertices, else ``InputError``.

    Args:
        x: vertex indices [m, 3] of an integer dtype, one row per triangle.
        n_vertices: the mesh's vertex count: every index must lie in [0, n_vertices).
        name: what is checked, the start of every message.
        allow_empty: accept no faces ([0, 3], returned as int64) instead of refusing an empty mesh.

    The ``InputError`` names a wrong shape, no faces (unless ``allow_empty``), a non-integer dtype, or how many
    faces index outside [0, n_vertices) and the first of them."""
    arr = _numpy(x, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} must be [m, 3] vertex indices (one row per triangle), got {_shape(arr)}")
    if len(arr) == 0:
        if allow_empty:
            return arr.astype(np.int64, copy=False)
        raise InputError(f"{name} has no triangles (an empty mesh)")
    if not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"{name} must hold integer vertex indices, got dtype {arr.dtype}")
    outside = (arr < 0) | (arr >= n_vertices)
    if outside.any():
        rows = outside.any(1)
        first = int(np.argmax(rows))
        raise InputError(
            f"{name} indexes vertices outside [0, {n_vertices}) in {int(rows.sum())} of {len(arr)} "
            f"faces; the first is face {first} {arr[first].tolist()}"
        )
    return arr.astype(np.int64, copy=False)


def mesh(V, F, name: str = "", min_vertices: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``(V, F)`` of a triangle mesh with at least one face: V float64 [n, 3], F int64 [m, 3]; else ``InputError``.

    Args:
        V: vertex positions [n, 3], checked as :func:`points` (at least ``min_vertices`` of them).
        F: triangles [m, 3], checked as :func:`faces` against ``len(V)``.
        name: the mesh's name: messages start ``"{name}: V"`` and ``"{name}: F"`` (just ``V`` / ``F`` when
            ``name`` is empty).
        min_vertices: the fewest vertices accepted."""
    prefix = f"{name}: " if name else ""
    V = points(V, f"{prefix}V", min_count=min_vertices)
    return V, faces(F, len(V), f"{prefix}F")


MEMORY_SHARE = 0.5  # refuse single requests above this share of the physical memory: the rest is the system's


def _physical_memory() -> int | None:
    """Bytes of physical memory, or None where ``os.sysconf`` cannot tell (then nothing is refused)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):  # no sysconf (Windows) or no such name
        return None


def affordable(n_bytes: int, what: str) -> None:
    """Raise ``InputError`` when ``n_bytes`` (an estimate of what ``what`` will allocate) exceeds half of the
    physical memory (``MEMORY_SHARE``); where the memory's size cannot be read, nothing is refused.

    Asked *before* allocating, so the answer is one line naming the request, not numpy's ``ArrayMemoryError`` or
    the kernel's OOM killer. ``what`` names the request as the user made it, e.g.
    ``"a mesh of n_points=2000000000 vertices"``."""
    total = _physical_memory()
    if total is None or n_bytes <= MEMORY_SHARE * total:
        return
    gib = 2.0**30
    raise InputError(
        f"{what} needs about {n_bytes / gib:.1f} GiB of memory, more than this machine can hold: the "
        f"limit is {MEMORY_SHARE * total / gib:.1f} GiB (half of its {total / gib:.1f} GiB); ask for less"
    )


def camera_view(view, who: str = "view") -> tuple[float, ...]:
    """A render's camera as a tuple of floats: ``(azimuth, elevation)`` in degrees, or a whole
    ``rendering_metadata.txt`` row of 5 numbers (azimuth, elevation, in-plane rotation, distance, field of view).

    ``view``: numbers (any nesting) or a text such as ``"30,25"``; anything else (another count, NaN or Inf, not
    numbers) is one ``InputError`` naming ``who``."""
    values = view
    if isinstance(view, str):
        try:
            values = [float(v) for v in view.split(",")]
        except ValueError:
            values = []
    flat = np.ravel(np.asarray(values, dtype=object))
    try:
        flat = np.asarray(flat, np.float64)
    except (TypeError, ValueError):
        flat = np.zeros(0)
    if len(flat) not in (2, 5) or not np.isfinite(flat).all():
        raise InputError(
            f"{who} {view!r}: expected (AZIMUTH, ELEVATION) in degrees, e.g. (30, 25), or a "
            "rendering_metadata.txt row of 5 numbers"
        )
    return tuple(float(v) for v in flat)
