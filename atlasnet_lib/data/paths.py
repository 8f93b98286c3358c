"""Where the data lives: the CC0 object set, the preprocessing cache, anny's model cache.

Two environment variables, each overridable by a function argument:

- ``ATLASNET_DATA``  root of the CC0 object set (``manifest.csv`` + ``<category>/*.glb``).
- ``ATLASNET_CACHE`` root of everything this package computes (point clouds, renders, bodies).

Outside a clone neither has a default: an installed wheel asks for them by name. In a clone of the project, where
neither an argument nor the variable says, they are the clone's ``../shared/data/objects`` and ``cache/``
(:func:`atlasnet_lib.checkout.default_folder`); nothing sets the variables.

anny keeps its own (large) model cache; it goes to ``$ATLASNET_CACHE/anny`` unless ``ANNY_CACHE_DIR`` is set.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..checkout import default_folder

FETCH_HINT = "python -m atlasnet_lib.data.fetch --dest <dir>   (then export ATLASNET_DATA=<dir>)"


def data_root(root: str | os.PathLike | None = None) -> Path:
    """The CC0 object set's folder: the argument, else $ATLASNET_DATA, else (in a clone) ``../shared/data/objects``.

    ``FileNotFoundError`` with the download command when none is given or the folder has no ``manifest.csv``."""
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
    """Point anny at $ATLASNET_CACHE/anny unless the user chose ANNY_CACHE_DIR, and quiet warp's start-up banner;
    returns anny's cache folder. Call before importing anny (anny reads the variable at import time).

    Deliberately independent of per-call cache arguments: anny's cache is slow to build and large, so every caller
    (tests with temporary caches included) shares one."""
    if "ANNY_CACHE_DIR" not in os.environ:
        os.environ["ANNY_CACHE_DIR"] = str(cache_root() / "anny")
    import warp  # anny's skinning runs on warp: at warp's default level (INFO) its start-up banner lands in notebooks

    if warp.config.log_level == 20:
        warp.config.log_level = 30
    return Path(os.environ["ANNY_CACHE_DIR"])
