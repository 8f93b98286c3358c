"""Tooling of the project's checkout, apart from the library: what the notebooks, CI and the main job need.

- :mod:`atlasnet_lib.checkout` the repository root and its folders (notebooks, checkpoints/laptop, runs, out, cache)
- :mod:`.modes`     ``quick_mode()`` / ``retrain_mode()``: the ``ATLASNET_QUICK`` / ``ATLASNET_RETRAIN`` switches
- :mod:`.laptop`    the committed laptop checkpoints, loaded or retrained from their recorded commands
- :mod:`.sequence`  executes the notebook sequence (``python -m atlasnet_lib.paper notebooks``, the main job)
- :mod:`.demo`      ``python -m atlasnet_lib.paper demo``: patches fitted directly to one CC0 shape, mesh + picture

Everything else in atlasnet_lib works from an installed wheel and takes its folders as arguments or from
``$ATLASNET_DATA`` / ``$ATLASNET_CACHE``; in a clone, where neither is given, it reads the clone's own folders, so a
notebook opened in JupyterLab finds the data with no set-up. Importing this package changes nothing.
"""

from ...checkout import LAPTOP_DIR, NOTEBOOK_DIR, OUT_DIR, REPO, RUNS_DIR, notebook_out, repo_root
from .laptop import checkpoint_root, laptop_checkpoint, laptop_record, retrain_checkpoint
from .modes import quick_mode, retrain_mode

__all__ = [
    "quick_mode",
    "retrain_mode",
    "laptop_checkpoint",
    "laptop_record",
    "checkpoint_root",
    "retrain_checkpoint",
    "REPO",
    "NOTEBOOK_DIR",
    "LAPTOP_DIR",
    "RUNS_DIR",
    "OUT_DIR",
    "notebook_out",
    "repo_root",
]
