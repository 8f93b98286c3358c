"""Where the data lives: the CC0 object set, the preprocessing cache, anny's model cache.

Two environment variables, each overridable by a function argument:

- ``ATLASNET_DATA``  root of the CC0 object set (``manifest.csv`` + ``<category>/*.glb``).
- ``ATLASNET_CACHE`` root of everything this package computes (point clouds, renders, bodies).

Neither has a default here: the library knows no repository, so it runs the same from an installed wheel. In a
clone of the project, ``atlasnet_lib.notebook`` (imported by the notebooks, the command line and the tests) sets
them to ``<repo>/../shared/data/objects`` and ``<repo>/cache`` unless they are set.

anny keeps its own ~790 MB model cache; it goes to ``$ATLASNET_CACHE/anny`` unless ``ANNY_CACHE_DIR`` is set.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

FETCH_HINT = "python -m atlasnet_lib.data.fetch --dest <dir>   (then export ATLASNET_DATA=<dir>)"


def data_root(root: str | os.PathLike | None = None) -> Path:
    """The CC0 object set: the argument, else $ATLASNET_DATA."""
    candidate = root or os.environ.get("ATLASNET_DATA")
    if not candidate:
        raise FileNotFoundError(f"no object set given: pass its folder as an argument or set $ATLASNET_DATA to it. "
                                f"Download it with: {FETCH_HINT}")
    path = Path(candidate)
    if not (path / "manifest.csv").is_file():
        how = "argument" if root else "$ATLASNET_DATA"
        raise FileNotFoundError(f"no object set at {path} ({how}): manifest.csv is missing. "
                                f"Download it with: {FETCH_HINT}")
    return path


def cache_root(root: str | os.PathLike | None = None) -> Path:
    """Cache of preprocessed data: the argument, else $ATLASNET_CACHE (created)."""
    candidate = root or os.environ.get("ATLASNET_CACHE")
    if not candidate:
        raise FileNotFoundError("no cache folder given: pass it as an argument or set $ATLASNET_CACHE to a folder "
                                "where atlasnet_lib may keep the data it computes (point clouds, renders, bodies)")
    path = Path(candidate)
    path.mkdir(parents=True, exist_ok=True)
    return path


def configure_anny_cache() -> Path:
    """Point anny at $ATLASNET_CACHE/anny unless the user chose ANNY_CACHE_DIR; call before importing anny
    (anny reads the variable at import time). Deliberately independent of per-call cache arguments: anny's
    cache costs minutes and ~790 MB to build, so every caller (tests with temporary caches included) shares it."""
    if "ANNY_CACHE_DIR" not in os.environ:
        os.environ["ANNY_CACHE_DIR"] = str(cache_root() / "anny")
    return Path(os.environ["ANNY_CACHE_DIR"])


def atomic_write(path: str | os.PathLike, write, overwrite: bool = True) -> Path:
    """Call ``write(tmp_path)`` then rename onto ``path``, so a crash never leaves a half-written file.

    The temporary name keeps the real suffix because numpy/PIL pick the format from it. ``overwrite=False``
    raises ``FileExistsError`` if ``path`` exists when the file is put in place (a hard link, which unlike a
    rename refuses to replace: no window between the check and the write).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix="".join(path.suffixes[-1:]))
    os.close(fd)
    try:
        write(tmp)
        # mkstemp makes the file 0600; give it what a plain open() would: the existing file's mode, else 0666 & ~umask
        os.chmod(tmp, _existing_mode(path))
        if overwrite:
            os.replace(tmp, path)
        else:
            _place_new(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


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
