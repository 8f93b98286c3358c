"""The two switches the notebooks read from the environment (set by CI, ``run.sh`` or the reader)."""

from __future__ import annotations

import os

__all__ = ["quick_mode", "retrain_mode"]


def quick_mode() -> bool:
    """True when ``ATLASNET_QUICK=1``: notebooks shrink their training and sample sizes (CI runs them so),
    running every cell with the same code."""
    return os.environ.get("ATLASNET_QUICK", "") == "1"


def retrain_mode() -> bool:
    """True when ``ATLASNET_RETRAIN=1``: notebooks retrain every model with the laptop preset instead of loading
    the project's checkpoints."""
    return os.environ.get("ATLASNET_RETRAIN", "") == "1"
