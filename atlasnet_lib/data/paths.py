"""Where the data lives: the CC0 object set, the preprocessing cache, anny's model cache.

Two environment variables, each overridable by a function argument:

- ``ATLASNET_DATA``  root of the CC0 object set (``manifest.csv`` + ``<category>/*.glb``).
- ``ATLASNET_CACHE`` root of everything this package computes (point clouds, renders, bodies).

Outside a clone neither has a default: an installed wheel asks for them by name. In a clone of the project, where
neither an argument nor the variable says, they are the clone's ``../shared/data/objects`` and ``cache/``
(:func:`atlasnet_lib.checkout.default_folder`); nothing sets the variables.

anny keeps its own ~790 MB model cache; it goes to ``$ATLASNET_CACHE/anny`` unless ``ANNY_CACHE_DIR`` is set.
"""

from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path

from ..checkout import default_folder
from ..checks import OutputError

FETCH_HINT = "python -m atlasnet_lib.data.fetch --dest <dir>   (then export ATLASNET_DATA=<dir>)"


def data_root(root: str | os.PathLike | None = None) -> Path:
    """The CC0 object set: the argument, else $ATLASNET_DATA, else (in a clone) ``../shared/data/objects``."""
    candidate = root or os.environ.get("ATLASNET_DATA") or default_folder("ATLASNET_DATA")
    if not candidate:
        raise FileNotFoundError(
            f"no object set given: pass its folder as an argument or set $ATLASNET_DATA to it. "
            f"Download it with: {FETCH_HINT}"
        )
    path = Path(candidate)
    if not (path / "manifest.csv").is_file():
        how = "argument" if root else "$ATLASNET_DATA" if os.environ.get("ATLASNET_DATA") else "the clone's default"
        raise FileNotFoundError(
            f"no object set at {path} ({how}): manifest.csv is missing. Download it with: {FETCH_HINT}"
        )
    return path


def cache_root(root: str | os.PathLike | None = None) -> Path:
    """Cache of preprocessed data: the argument, else $ATLASNET_CACHE, else (in a clone) ``cache/``; created."""
    candidate = root or os.environ.get("ATLASNET_CACHE") or default_folder("ATLASNET_CACHE")
    if not candidate:
        raise FileNotFoundError(
            "no cache folder given: pass it as an argument or set $ATLASNET_CACHE to a folder "
            "where atlasnet_lib may keep the data it computes (point clouds, renders, bodies)"
        )
    path = Path(candidate)
    path.mkdir(parents=True, exist_ok=True)
    return path


def configure_anny_cache() -> Path:
    """Point anny at $ATLASNET_CACHE/anny unless the user chose ANNY_CACHE_DIR; call before importing anny
    (anny reads the variable at import time). Deliberately independent of per-call cache arguments: anny's
    cache costs minutes and ~790 MB to build, so every caller (tests with temporary caches included) shares it."""
    if "ANNY_CACHE_DIR" not in os.environ:
        os.environ["ANNY_CACHE_DIR"] = str(cache_root() / "anny")
    import warp  # anny's skinning runs on warp: at warp's default level (INFO) its start-up banner lands in notebooks

    if warp.config.log_level == 20:
        warp.config.log_level = 30
    return Path(os.environ["ANNY_CACHE_DIR"])


def atomic_write(path: str | os.PathLike, write, overwrite: bool = True, temp_suffix: str | None = None) -> Path:
    """Call ``write(tmp_path)`` then rename onto ``path``, so a crash never leaves a half-written file.

    The temporary name keeps the real suffix because numpy/PIL pick the format from it; ``temp_suffix`` names it
    ``.{name}.XXXX{temp_suffix}`` instead (checkpoints: ``.tmp``, which a resumed run recognises as its own).
    ``overwrite=False`` raises ``FileExistsError`` if ``path`` exists when the file is put in place (a hard link,
    which unlike a rename refuses to replace: no window between the check and the write).

    A folder that cannot take the file -- no space left, a read-only file system, no permission, a quota, a file
    where a folder should be -- raises ``checks.OutputError`` naming ``path`` and the cause, after removing the
    temporary file: nothing is left behind.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as exc:  # some ancestor of path is a file
        blocker = next((p for p in reversed(path.parents) if p.exists() and not p.is_dir()), path.parent)
        raise OutputError(f"{path}: cannot write: {blocker} is a file, not a folder") from exc
    except OSError as exc:
        if exc.errno in UNWRITABLE:
            raise _output_error(path, exc) from exc
        raise
    prefix, suffix = (f".{path.name}.", temp_suffix) if temp_suffix else (f".{path.stem}.", "".join(path.suffixes[-1:]))
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=prefix, suffix=suffix)
    except OSError as exc:
        if exc.errno in UNWRITABLE:
            raise _output_error(path, exc) from exc
        raise
    os.close(fd)
    try:
        write(tmp)
        # mkstemp makes the file 0600; give it what a plain open() would: the existing file's mode, else 0666 & ~umask
        os.chmod(tmp, _existing_mode(path))
        if overwrite:
            os.replace(tmp, path)
        else:
            _place_new(tmp, path)
    except BaseException as exc:
        cause = _unwritable_cause(exc, path, tmp)  # before the unlink, which frees the space a full disk lacked
        if os.path.exists(tmp):
            os.unlink(tmp)
        if cause is not None:
            raise _output_error(path, cause) from exc
        raise
    return path


# What a folder can answer a write with that the user fixes by writing elsewhere (or freeing space): reported as
# checks.OutputError. Other OSErrors (an I/O error, a bug passing a bad name) keep their type and traceback.
UNWRITABLE = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG}


def _output_error(path: Path, exc: OSError) -> OutputError:
    return OutputError(f"{path}: cannot write: {os.strerror(exc.errno).lower()}")


def _unwritable_cause(exc: BaseException, path: Path, tmp: str) -> OSError | None:
    """The ``UNWRITABLE`` OSError about the output behind ``exc``: ``exc`` itself, or one it was raised while
    handling -- torch.save answers a full disk with ``RuntimeError: [enforce fail at inline_container.cc]`` raised
    while closing its zip writer after the ``OSError``."""
    if not isinstance(exc, Exception):  # an interrupt stays an interrupt
        return None
    seen, short_write = set(), False
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in UNWRITABLE and _names_output(exc, path, tmp):
            return exc
        short_write |= isinstance(exc, OSError) and exc.errno is None
        exc = exc.__cause__ or exc.__context__
    # numpy's tofile reports a full disk as "OSError: 300000 requested and 16352 written", without errno
    if short_write and _free_bytes(path.parent) < FULL_BELOW:
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return None


FULL_BELOW = 1 << 20  # bytes: a failed write into a folder with less free space than this met a full disk


def _free_bytes(folder: Path) -> float:
    try:
        st = os.statvfs(folder)
    except (AttributeError, OSError):  # no statvfs (Windows): cannot tell
        return float("inf")
    # root may fill the blocks reserved for it, others only the available ones
    return (st.f_bfree if os.name == "posix" and os.geteuid() == 0 else st.f_bavail) * st.f_frsize


def _names_output(exc: OSError, path: Path, tmp: str) -> bool:
    """Whether ``exc`` is about the output (no file name: a failed write to the open temp file; or the temp file,
    the output, their folder) rather than some other file ``write`` touched, e.g. a source it read."""
    if exc.filename is None:
        return True
    ours = {os.path.abspath(p) for p in (tmp, path, path.parent)}
    return os.path.abspath(os.fsdecode(exc.filename)) in ours


def _existing_mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _place_new(tmp: str, path: Path) -> None:
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise FileExistsError(f"{path} already exists") from None
    except OSError:  # a file system without hard links: check, then rename
        if path.exists():
            raise FileExistsError(f"{path} already exists") from None
        os.replace(tmp, path)
        return
    os.unlink(tmp)
