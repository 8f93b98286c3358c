"""Rebuild the laptop-scale analogues of Table 1 (auto-encoding) and the supplementary FAUST table from the
project's checkpoints, print them beside the paper's numbers, and check the paper's claims.

    python -m atlasnet_lib reproduce [--quick]

Conventions (paper section 5): Chamfer is squared, mean both ways, on 2500 points, reported x10^3 (x10^4 for
FAUST); Metro is the symmetric mean Euclidean surface distance (also the symmetric max, what the official code
parses from METRO), reported x10; F-score at squared distance 0.001. Generated meshes: the regular template grid
propagated to 3D (AtlasNet), screened Poisson on the predicted oriented points with tangent-plane augmentation
(Points baseline + normals). Oracles: PSR on 2500 ground-truth points with normals, and on every scanned point.
``--quick`` (for the test suite) uses the first few test shapes and fewer Metro samples: same code, rougher numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from .losses import chamfer_distance, fscore
from .meshing import grid_mesh
from .training import load_model, model_inputs, predict_points

__all__ = ["PAPER_TABLE1", "PAPER_FAUST", "CHECKPOINT_DIR", "table1", "faust_table", "claims", "reproduce"]

CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "checkpoints" / "laptop"

# Table 1 of the paper: CD x1e3, Metro x10 (None where the paper prints "-").
PAPER_TABLE1 = {
    "Oracle 2500 pts": (0.85, 1.56), "Oracle 125K pts": (None, 1.26),
    "Points baseline": (1.91, None), "Points baseline + normals": (2.15, 1.82),
    "Ours - 1 patch": (1.84, 1.53), "Ours - 1 sphere": (1.72, 1.52), "Ours - 5 patches": (1.57, 1.48),
    "Ours - 25 patches": (1.56, 1.47), "Ours - 125 patches": (1.51, 1.41),
}
TABLE1_CHECKPOINTS = {
    "Points baseline": "ae_points", "Points baseline + normals": "ae_points_normals",
    "Ours - 1 patch": "ae_1patch", "Ours - 1 sphere": "ae_sphere", "Ours - 5 patches": "ae_5patches",
    "Ours - 25 patches": "ae_25patches",
}
# Supplementary FAUST table: CD x1e4, Metro x10.
PAPER_FAUST = {"25 patches": (15.47, 11.62), "1 Sphere": (15.78, 15.22), "1 Ref. Human": (16.39, 13.46)}
FAUST_CHECKPOINTS = {"25 patches": "humans_25patches", "1 Sphere": "humans_sphere",
                     "1 Ref. Human": "humans_ref_human"}


@dataclass(frozen=True)
class Budget:
    n_shapes: int | None  # test shapes evaluated (None: all)
    metro_samples: int
    mesh_points: int  # vertices of the generated grid mesh for Metro
    psr_depth: int

    @classmethod
    def of(cls, quick: bool) -> "Budget":
        return cls(4, 5_000, 2_500, 6) if quick else cls(None, 30_000, 10_000, 8)


def _metro(V, F, gt, budget: Budget, seed: int) -> tuple[float, float]:
    from .metrics import metro_distance

    res = metro_distance(V, F, gt[0], gt[1], n_samples=budget.metro_samples, seed=seed)
    return res.mean, res.max


def _generated_mesh(model, cfg, x: torch.Tensor, budget: Budget, seed: int):
    """The mesh the paper would measure by Metro for this model, or None (Points baseline without normals)."""
    if cfg.model == "points":
        if not cfg.predict_normals:
            return None
        from .poisson import psr_mesh_from_points

        out = model(x)[0].numpy()
        normals = out[:, 3:] / np.linalg.norm(out[:, 3:], axis=1, keepdims=True).clip(1e-12)
        return psr_mesh_from_points(out[:, :3], normals, augment=True, seed=seed, depth=budget.psr_depth)
    latent = model.encoder(x)
    tm = model.template_mesh
    V, F, _ = grid_mesh(lambda s: model.decode(latent, s), cfg.template, cfg.n_patches, budget.mesh_points,
                        mesh=None if tm is None else (tm[0].numpy(), tm[1].numpy()))
    return V, F


@torch.no_grad()
def evaluate_checkpoint(path: Path, dataset, budget: Budget, progress: bool = False) -> dict:
    """Per-shape mean CD, F-score and Metro (mean, max) of one checkpoint on ``dataset`` (regular sampling)."""
    model, cfg = load_model(path)
    n = len(dataset) if budget.n_shapes is None else min(budget.n_shapes, len(dataset))
    cds, fs, means, maxes = [], [], [], []
    for i in tqdm(range(n), desc=path.stem, disable=not progress, leave=False):
        item = dataset[i]
        batch = {k: v[None] for k, v in item.items() if isinstance(v, torch.Tensor)}
        x = model_inputs(batch, cfg, torch.device("cpu"))
        pred = predict_points(model, x, cfg, regular=True)[..., :3]
        res = chamfer_distance(pred, batch["points"])
        cds.append(res.loss.item())
        fs.append(fscore(res.dist_xy, res.dist_yx).item())
        mesh = _generated_mesh(model, cfg, x, budget, seed=i)
        if mesh is not None:
            m = _metro(mesh[0], mesh[1], dataset.ground_truth_mesh(i), budget, seed=i)
            means.append(m[0])
            maxes.append(m[1])
    return {"chamfer": float(np.mean(cds)), "fscore": float(np.mean(fs)),
            "metro_mean": float(np.mean(means)) if means else None,
            "metro_max": float(np.mean(maxes)) if maxes else None, "n_shapes": n}


def _oracles(dataset, budget: Budget, progress: bool) -> dict:
    from .metrics import oracle_psr

    n = len(dataset) if budget.n_shapes is None else min(budget.n_shapes, len(dataset))
    cd, m2500, mall = [], [], []
    for i in tqdm(range(n), desc="oracles", disable=not progress, leave=False):
        dataset.set_epoch(0)
        eval_points = dataset[i]["points"]
        dataset.set_epoch(1)  # an independent draw of 2500 ground-truth points with normals
        item = dataset[i]
        dataset.set_epoch(0)
        cd.append(chamfer_distance(item["points"][None], eval_points[None]).loss.item())
        gt = dataset.ground_truth_mesh(i)
        V, F = oracle_psr(item["points"].numpy(), item["normals"].numpy(), n_points=None, seed=i,
                          depth=budget.psr_depth)
        m2500.append(_metro(V, F, gt, budget, seed=i)[0])
        points, normals = dataset.raw_cloud(i)
        center, scale = dataset.normalization_of(i)
        V, F = oracle_psr((points - center) / scale, normals, n_points=None, seed=i, depth=budget.psr_depth)
        mall.append(_metro(V, F, gt, budget, seed=i)[0])
    return {"Oracle 2500 pts": {"chamfer": float(np.mean(cd)), "metro_mean": float(np.mean(m2500))},
            "Oracle 125K pts": {"chamfer": None, "metro_mean": float(np.mean(mall))}}


def table1(budget: Budget, checkpoints: Path = CHECKPOINT_DIR, progress: bool = True) -> dict:
    from .data import ShapeNetDataset, preprocess_objects

    preprocess_objects()
    test = ShapeNetDataset(split="test", n_points=2500)
    rows = _oracles(test, budget, progress)
    for row, name in TABLE1_CHECKPOINTS.items():
        rows[row] = evaluate_checkpoint(checkpoints / f"{name}.pt", test, budget, progress)
    return rows


def faust_table(budget: Budget, checkpoints: Path = CHECKPOINT_DIR, progress: bool = True) -> dict:
    from .data import HumansDataset

    test = HumansDataset(split="test", n_points=2500)
    return {row: evaluate_checkpoint(checkpoints / f"{name}.pt", test, budget, progress)
            for row, name in FAUST_CHECKPOINTS.items()}


def claims(t1: dict, faust: dict) -> dict[str, bool]:
    """The paper's claims, checked on our numbers (Chamfer; lower is better)."""
    cd = {k: v["chamfer"] for k, v in t1.items()}
    return {
        "25 patches beat the Points baseline (CD)": cd["Ours - 25 patches"] < cd["Points baseline"],
        "more patches are no worse (CD: 25 <= 5 <= 1)":
            cd["Ours - 25 patches"] <= cd["Ours - 5 patches"] <= cd["Ours - 1 patch"],
        "1 sphere beats 1 patch (CD)": cd["Ours - 1 sphere"] < cd["Ours - 1 patch"],
        "predicting normals worsens the baseline's CD": cd["Points baseline + normals"] >= cd["Points baseline"],
        "FAUST: 25 patches no worse than the sphere (CD)": faust["25 patches"]["chamfer"] <= faust["1 Sphere"]["chamfer"],
    }


def _fmt(x, scale, digits=2):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x * scale:.{digits}f}"


def format_tables(t1: dict, faust: dict) -> str:
    lines = ["Table 1 analogue (CC0 ShapeNet-lite test split): CD x1e3 on 2500 points, Metro x10, F-score@0.001",
             f"{'method':28s} {'CD':>7s} {'paper':>6s} {'Metro':>7s} {'paper':>6s} {'Metro max':>9s} {'F':>6s}"]
    for row, (pcd, pmetro) in PAPER_TABLE1.items():
        r = t1.get(row)
        if r is None:
            lines.append(f"{row:28s} {'':>7s} {_fmt(pcd, 1):>6s} {'':>7s} {_fmt(pmetro, 1):>6s}  (not trained here)")
            continue
        lines.append(f"{row:28s} {_fmt(r['chamfer'], 1e3):>7s} {_fmt(pcd, 1):>6s} {_fmt(r.get('metro_mean'), 10):>7s} "
                     f"{_fmt(pmetro, 1):>6s} {_fmt(r.get('metro_max'), 10):>9s} {_fmt(r.get('fscore'), 1):>6s}")
    lines += ["", "FAUST analogue (anny humans, 50 test bodies): CD x1e4, Metro x10",
              f"{'method':28s} {'CD':>7s} {'paper':>6s} {'Metro':>7s} {'paper':>6s}"]
    for row, (pcd, pmetro) in PAPER_FAUST.items():
        r = faust[row]
        lines.append(f"{row:28s} {_fmt(r['chamfer'], 1e4):>7s} {_fmt(pcd, 1):>6s} {_fmt(r['metro_mean'], 10):>7s} "
                     f"{_fmt(pmetro, 1):>6s}")
    return "\n".join(lines)


def reproduce(quick: bool = False, checkpoints: Path = CHECKPOINT_DIR, progress: bool = True) -> dict:
    budget = Budget.of(quick)
    missing = [n for n in (*TABLE1_CHECKPOINTS.values(), *FAUST_CHECKPOINTS.values())
               if not (checkpoints / f"{n}.pt").is_file()]
    if missing:
        raise FileNotFoundError(f"missing checkpoints in {checkpoints}: {missing}; train them with "
                                f"python scripts/train_checkpoints.py {' '.join(missing)}")
    t1 = table1(budget, checkpoints, progress)
    faust = faust_table(budget, checkpoints, progress)
    print(format_tables(t1, faust))
    checked = claims(t1, faust)
    for claim, holds in checked.items():
        print(f"  [{'holds' if holds else 'FAILS'}] {claim}")
    return {"quick": quick, "claims": checked, "table1": t1, "faust": faust}
