"""Precise batch-norm on finished object checkpoints: is it worth adopting? Test CD x10^3 with the running
averages, then with the encoder's statistics re-estimated (``recalibrate_batch_norm``, 300 augmented training
batches, as ``bn_recalibration=300`` would at the end of training) from five different epochs' batches.

    python benchmarks/precise_bn.py [NAME ...]     # default ae_25patches ae_5patches -> benchmarks/precise_bn.json

The spread across the five re-estimates says how much the 26-shape test figure moves with the statistics alone.
The last printed line is the JSON summary.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from atlasnet_lib.api import load
from atlasnet_lib.data import open_dataset
from atlasnet_lib.evaluation import evaluate
from atlasnet_lib.paper.notebook import LAPTOP_DIR as CHECKPOINTS
from atlasnet_lib.training import recalibrate_batch_norm

EPOCHS = (0, 300, 700, 1100, 1499)  # whose (augmented) training batches re-estimate the statistics
BATCHES = 300


def measure(name: str) -> dict:
    path = CHECKPOINTS / f"{name}.pt"
    model = load(path)
    cfg = model.cfg
    test = open_dataset("objects", "test", cfg)
    train = open_dataset("objects", "train", cfg, augment=True)
    row = {"running_averages": round(evaluate(model, test)["chamfer"] * 1e3, 3), "re_estimated": []}
    for epoch in EPOCHS:
        model = load(path)
        cfg = model.cfg
        train.set_epoch(epoch)
        recalibrate_batch_norm(model, train, cfg, BATCHES)
        row["re_estimated"].append(round(evaluate(model, test)["chamfer"] * 1e3, 3))
        print(name, "epoch", epoch, row["re_estimated"][-1], flush=True)
    row["re_estimated_mean"] = round(float(np.mean(row["re_estimated"])), 3)
    row["re_estimated_spread"] = round(float(np.ptp(row["re_estimated"])), 3)
    return row


def main() -> None:
    torch.set_num_threads(1)
    names = sys.argv[1:] or ["ae_25patches", "ae_5patches"]
    out = {"unit": "test CD x10^3", "batches": BATCHES, "epochs": list(EPOCHS), **{n: measure(n) for n in names}}
    dst = Path(__file__).with_suffix(".json")
    tmp = dst.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, indent=1) + "\n")
    tmp.replace(dst)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
