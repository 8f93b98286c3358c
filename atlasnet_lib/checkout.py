"""The project's checkout: the one place that knows where the repository is and how it is laid out.

The rest of atlasnet_lib takes its folders as arguments or from environment variables, so it runs from an installed
wheel with no repository around it; only where it looks by default differs in a clone (:func:`default_folder`).
Nothing here changes the environment. Here, and only here, are the folders a clone of the project has:

- ``notebooks/``         the executed notebook sequence
- ``checkpoints/laptop`` the committed laptop checkpoints and their JSON records
- ``runs/``              training runs (retrained checkpoints go to ``runs/<name>/``)
- ``out/``               what the main job and the tests write
- ``cache/``             the default ``$ATLASNET_CACHE``
- ``../shared/data/objects`` beside the clone: the default ``$ATLASNET_DATA`` when it exists
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "REPO",
    "NOTEBOOK_DIR",
    "LAPTOP_DIR",
    "RUNS_DIR",
    "OUT_DIR",
    "CACHE_DIR",
    "SHARED_OBJECTS",
    "in_checkout",
    "repo_root",
    "notebook_out",
    "default_folder",
]

# atlasnet_lib/checkout.py -> the folder holding atlasnet_lib/: the clone's root, when this is a clone.
REPO = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = REPO / "notebooks"
LAPTOP_DIR = REPO / "checkpoints" / "laptop"
RUNS_DIR = REPO / "runs"
OUT_DIR = REPO / "out"
CACHE_DIR = REPO / "cache"
SHARED_OBJECTS = REPO.parent / "shared" / "data" / "objects"


def in_checkout() -> bool:
    """True when atlasnet_lib is imported from a clone of the project (not from an installed wheel)."""
    return (REPO / "pyproject.toml").is_file() and NOTEBOOK_DIR.is_dir()


def repo_root() -> Path:
    """The clone's root folder; raises ``FileNotFoundError`` when atlasnet_lib is installed outside one."""
    if not in_checkout():
        raise FileNotFoundError(
            f"atlasnet_lib at {REPO / 'atlasnet_lib'} is not in a clone of the project (no "
            f"pyproject.toml and notebooks/ beside it): the notebooks, checkpoints/laptop and "
            f"runs/ exist only in a clone; pass the folders you mean explicitly"
        )
    return REPO


def notebook_out(name: str) -> Path:
    """The folder notebook ``name`` writes its files to, created if missing: ``$ATLASNET_OUT``, which the notebook
    runner sets to ``OUT/<name>``, else ``<repo>/out/notebooks/<name>`` -- where the main job puts them."""
    path = Path(os.environ.get("ATLASNET_OUT") or OUT_DIR / "notebooks" / name)
    path.mkdir(parents=True, exist_ok=True)
    return path


def default_folder(variable: str) -> Path | None:
    """The clone's default folder for the environment variable ``variable``, or None.

    ``"ATLASNET_CACHE"``: ``<repo>/cache``; ``"ATLASNET_DATA"``: ``<repo>/../shared/data/objects`` when that
    folder holds an object set (its ``manifest.csv``), else None; None for either outside a clone. Any other name
    is a ``ValueError``. Read by :func:`atlasnet_lib.data.paths.data_root` / ``cache_root`` when neither an
    argument nor the variable says."""
    if not in_checkout():
        return None
    if variable == "ATLASNET_CACHE":
        return CACHE_DIR
    if variable == "ATLASNET_DATA":
        return SHARED_OBJECTS if (SHARED_OBJECTS / "manifest.csv").is_file() else None
    raise ValueError(f"default_folder: no default for {variable!r}")
