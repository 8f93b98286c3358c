"""Measuring a network on a dataset: the paper's Chamfer distance and the F-score, shape by shape.

One :func:`evaluate` serves everyone who measures a network on many shapes: ``an.evaluate`` and the CLI's
``evaluate``, the evaluations in a training run's history, and the paper's tables (which add Metro to it in
``atlasnet_lib.paper.reproduce``). Every measurement decodes the template's regular grid (paper 4.2: "All results
used this regular sampling") in float32, whatever precision the network trains or refines at.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from .checks import InputError
from .data import FirstItems, open_dataset
from .losses import chamfer_distance, fscore
from .models import ShapeNetwork, check_network, evaluating, unwrap

__all__ = ["evaluate", "FSCORE_THRESHOLD"]

# The F-score's distance threshold: squared distances, as the Chamfer loss measures them (a 0.0316 radius in the
# unit ball the shapes are normalised to).
FSCORE_THRESHOLD = 0.001


@torch.no_grad()
def evaluate(
    model: ShapeNetwork,
    data=None,
    split: str = "test",
    categories: list[str] | None = None,
    device: str | torch.device | None = None,
    *,
    n_shapes: int | None = None,
    batch_size: int | None = None,
    n_points: int | None = None,
    threshold: float = FSCORE_THRESHOLD,
    progress: bool = False,
) -> dict:
    """Mean Chamfer distance and F-score of ``model`` over a dataset, shape by shape.

    Each shape's points are decoded on the template's regular grid, in float32 whatever precision the network
    trains or refines at; the Chamfer distance is the paper's convention (squared distances, the mean of each
    direction, the two summed) and is taken on positions only (a Points network's normals are left out). The
    network is left in the mode it was in.

    Args:
        model: the network (one inside a ``DistributedDataParallel`` wrapper too).
        data: a ``--data`` spec (``objects``, ``humans``, ``shapenet:DIR``, ``faust:DIR``, ``folder:DIR``) whose
            ``split`` is opened for the network, or a dataset itself (items as in :mod:`atlasnet_lib.data`),
            measured as it is. Default: the data the network records it was trained on (else ``objects``), so a
            humans network is measured on bodies.
        split: ``"train"`` or ``"test"`` of a spec. A dataset is measured as it is: the report names its own
            ``split`` attribute when it has one, else this argument.
        categories: the categories to open from a spec. Default: the ones the network was trained on when ``data``
            is the spec it was trained on, so a leave-one-out network is measured on its own categories. Must be
            None with a dataset.
        device: where the network runs: it is moved there, as :func:`atlasnet_lib.reconstruct` moves it
            (default: where it is).
        n_shapes: measure only the first ``n_shapes`` shapes (all of them when there are fewer).
        batch_size: shapes decoded at once (default: the network's training batch, at most 32); the figures agree
            to float32 rounding whatever it is.
        n_points: generated points per shape, on the template grid (default: the network's ``cfg.n_points``; a
            Points baseline always outputs its own number).
        threshold: the F-score's threshold, a squared distance as the Chamfer loss measures them
            (:data:`atlasnet_lib.evaluation.FSCORE_THRESHOLD`).
        progress: show a progress bar.

    Returns:
        dict: ``chamfer`` (squared, as the losses are) and ``chamfer_x1e3`` (the paper's tables), ``fscore``,
        ``n_shapes``, ``per_shape`` (lists of each shape's ``chamfer``, ``fscore`` and ``name``, in dataset order),
        and what was measured: ``data`` (the spec, or the dataset's class name), ``categories`` (None: all of
        them), ``split``, ``precision`` (always ``"fp32"``: measurements decode in float32).

    ``InputError`` for an empty dataset, ``categories`` given with a dataset, a bad count or device, and (from
    :func:`~atlasnet_lib.data.open_dataset`) a bad split or categories that select no shape."""
    net = check_network(unwrap(model), "evaluate")
    _check_counts(net, n_shapes=n_shapes, batch_size=batch_size, n_points=n_points)
    dataset, spec, categories, split = _dataset(net, data, split, categories)
    if n_shapes is not None:
        dataset = FirstItems(dataset, n_shapes)
    if len(dataset) == 0:
        raise InputError(f"evaluate: the dataset ({spec}, {split}) is empty")
    if device is not None:
        net = net.to(_device(device))  # as reconstruct does: the network runs where it is asked to
    device = net.device
    loader = DataLoader(dataset, batch_size or min(net.cfg.batch_size, 32), shuffle=False)
    total_cd, total_f = 0.0, 0.0
    per_shape = {"chamfer": [], "fscore": [], "name": []}
    with evaluating(net):
        for batch in tqdm(loader, desc="evaluate", disable=not progress, leave=False):
            pred = net.predict(net.batch_inputs(batch, device), n_points=n_points)
            res = chamfer_distance(pred[..., :3], batch["points"].to(device))  # Points + normals: on positions
            f = fscore(res.dist_xy, res.dist_yx, threshold)
            total_cd += res.loss.sum().item()
            total_f += f.sum().item()
            per_shape["chamfer"] += res.loss.tolist()
            per_shape["fscore"] += f.tolist()
            per_shape["name"] += list(batch["name"]) if "name" in batch else [None] * len(res.loss)
    count = len(per_shape["chamfer"])
    return {
        "data": spec,
        "categories": categories,
        "split": split,
        "chamfer": total_cd / count,
        "chamfer_x1e3": total_cd / count * 1e3,
        "fscore": total_f / count,
        "n_shapes": count,
        "per_shape": per_shape,
        "precision": "fp32",
    }


def _check_counts(net: ShapeNetwork, **counts) -> None:
    """``n_shapes``, ``batch_size`` and ``n_points`` are None or whole numbers >= 1; a point cloud's size is fixed."""
    for name, value in counts.items():
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1):
            raise InputError(f"evaluate: {name} is a whole number >= 1 (or None for the default), got {value!r}")
    n_points = counts["n_points"]
    if n_points is not None and not net.has_surface and n_points != net.cfg.n_points:
        raise InputError(
            f"evaluate: {net.kind} always outputs its {net.cfg.n_points} points; n_points={n_points} applies to a "
            "network with a template (leave it None)"
        )


def _device(device) -> torch.device:
    """``device`` as a torch device, or one ``InputError`` saying what is wrong with it."""
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError):
        raise InputError(f"evaluate: device {device!r} is not a torch device (e.g. 'cpu', 'cuda', 'cuda:1')") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"evaluate: device {str(device)!r}, but this torch sees no CUDA device")
    return device


def _dataset(net: ShapeNetwork, data, split: str, categories: list[str] | None):
    """The dataset to measure, the name of its data, the categories it was opened with and its split."""
    if data is not None and not isinstance(data, str):
        if not (hasattr(data, "__len__") and hasattr(data, "__getitem__")) or isinstance(data, list | tuple):
            raise InputError(
                f"evaluate: data is a --data spec (e.g. 'objects') or a dataset of items, got {type(data).__name__}"
            )
        if categories is not None:
            raise InputError("evaluate: categories select from a --data spec; a dataset is measured as it is")
        return data, type(data).__name__, None, getattr(data, "split", split)
    trained = net.record
    spec = data or trained.data or "objects"
    if categories is None and spec == trained.data:
        categories = trained.categories
    # open_dataset checks the split and the categories: one place for every caller, training's too
    return open_dataset(spec, split, net.cfg, categories), spec, categories, split
