"""Measuring a network on a dataset: the paper's Chamfer distance and the F-score, shape by shape.

One :func:`evaluate` serves everyone who measures a network on many shapes: ``an.evaluate`` and the CLI's
``evaluate``, the evaluations in a training run's history, and the paper's tables (which add Metro to it in
``atlasnet_lib.paper.reproduce``). Every measurement decodes the template's regular grid (paper 4.2: "All results
used this regular sampling") in float32, whatever precision the network trains or refines at.
"""

from __future__ import annotations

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
    """Mean Chamfer (the paper's convention: squared distances, mean both ways) and F-score of ``model`` over a
    dataset, each shape's points decoded on the template's regular grid.

    ``data``: a ``--data`` spec (``objects``, ``humans``, ``shapenet:DIR``, ``faust:DIR``, ``folder:DIR``) whose
    ``split`` is opened for the network, or a dataset itself (items as in :mod:`atlasnet_lib.data`). By default the
    data and categories the network records it was trained on, so a humans network is measured on bodies and a
    leave-one-out network on its own categories. ``n_shapes``: only the first ones. ``batch_size``: shapes decoded
    at once (default: the network's training batch, at most 32; the figures agree to float32 rounding whatever it
    is). ``n_points``: generated points per shape (default: the network's). The network is left in the mode it
    was in.

    Returns ``chamfer`` (squared, as the losses are) and ``chamfer_x1e3`` (the paper's tables), ``fscore``,
    ``n_shapes``, ``per_shape`` (each shape's ``chamfer`` and ``fscore``, in dataset order), and what was measured
    (``data``, ``categories``, ``split``, ``precision``)."""
    net = check_network(unwrap(model), "evaluate")
    dataset, spec, categories = _dataset(net, data, split, categories)
    if n_shapes is not None:
        dataset = FirstItems(dataset, n_shapes)
    if len(dataset) == 0:
        raise InputError(f"evaluate: the dataset ({spec}, {split}) is empty")
    device = net.device if device is None else torch.device(device)
    loader = DataLoader(dataset, batch_size or min(net.cfg.batch_size, 32), shuffle=False)
    total_cd, total_f = 0.0, 0.0
    per_shape = {"chamfer": [], "fscore": []}
    with evaluating(net):
        for batch in tqdm(loader, desc="evaluate", disable=not progress, leave=False):
            pred = net.predict(net.batch_inputs(batch, device), n_points=n_points)
            res = chamfer_distance(pred[..., :3], batch["points"].to(device))  # Points + normals: on positions
            f = fscore(res.dist_xy, res.dist_yx, threshold)
            total_cd += res.loss.sum().item()
            total_f += f.sum().item()
            per_shape["chamfer"] += res.loss.tolist()
            per_shape["fscore"] += f.tolist()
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


def _dataset(net: ShapeNetwork, data, split: str, categories: list[str] | None):
    """The dataset to measure, the name of its data, and the categories it was opened with."""
    if data is not None and not isinstance(data, str):
        if categories is not None:
            raise InputError("evaluate: categories select from a --data spec; a dataset is measured as it is")
        return data, type(data).__name__, None  # the report's "split" is then the caller's word for it
    trained = net.record
    spec = data or trained.data or "objects"
    if categories is None and spec == trained.data:
        categories = trained.categories
    return open_dataset(spec, split, net.cfg, categories), spec, categories
