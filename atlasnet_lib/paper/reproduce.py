"""Rebuild the laptop-scale analogues of Table 1 (auto-encoding) and the supplementary FAUST table from the
project's checkpoints, print them beside the paper's numbers, and check the paper's claims.

    python -m atlasnet_lib.paper reproduce [--quick] [--checkpoints DIR]   # default DIR: a clone's checkpoints/laptop

Conventions (paper section 5): Chamfer is squared, mean both ways, on 2500 points, reported x10^3 (x10^4 for
FAUST); Metro is the symmetric mean Euclidean surface distance (also the symmetric max, what the official code
parses from METRO), reported x10; F-score at squared distance 0.001. Generated meshes: the regular template grid
propagated to 3D (AtlasNet), screened Poisson on the predicted oriented points with tangent-plane augmentation
(Points baseline + normals). Oracles: PSR on 2500 ground-truth points with normals, and on every scanned point.
``--quick`` (for the test suite) uses the first few test shapes and fewer Metro samples: same code, rougher numbers.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.metadata
import inspect
import json
import math
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from .. import metrics, poisson
from ..api import evaluate, load
from ..data import HumansDataset, ShapeNetDataset, preprocess_objects
from ..data.paths import cache_root
from ..files import atomic_write
from ..losses import chamfer_distance, fscore
from ..metrics import icp_similarity, metro_distance, oracle_psr, subsample
from ..poisson import psr_mesh_from_points
from ..refine import RefineConfig, refine_many
from .figures import PAPER_FAUST, PAPER_PARAMETERIZATION, PAPER_TABLE1, PAPER_TABLE2, PAPER_TABLE3

__all__ = [
    "REFINED_ROWS",
    "HELD_OUT_ROW",
    "refined_rows",
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_FAUST",
    "PAPER_PARAMETERIZATION",
    "table1",
    "table2",
    "table3",
    "faust_table",
    "claims",
    "format_claims",
    "format_table1",
    "format_faust",
    "format_table2",
    "format_table3",
]

# Where checkpoints come from: a folder holding <name>.pt, or a function name -> path
# (e.g. atlasnet_lib.paper.notebook.laptop_checkpoint: the project's, retrained under ATLASNET_RETRAIN=1).
Checkpoints = str | Path | Callable[[str], Path]

# The networks of each row or column (their paper figures: atlasnet_lib.paper.figures)
TABLE1_CHECKPOINTS = {
    "Points baseline": "ae_points",
    "Points baseline + normals": "ae_points_normals",
    "Ours - 1 patch": "ae_1patch",
    "Ours - 1 sphere": "ae_sphere",
    "Ours - 5 patches": "ae_5patches",
    "Ours - 25 patches": "ae_25patches",
}
TABLE2_COLUMNS = {"Points baseline": "ae_points", "Ours - 1 patch": "ae_1patch", "Ours - 25 patches": "ae_25patches"}
FAUST_CHECKPOINTS = {"25 patches": "humans_25patches", "1 Sphere": "humans_sphere", "1 Ref. Human": "humans_ref_human"}


# Test-time refinement rows of Table 1 (3D-CODED's regression step on the 25-patch network, atlasnet_lib.refine).
REFINED_ROWS = {
    "Ours - 25 patches + refinement (latent)": "latent",
    "Ours - 25 patches + refinement (+ decoder)": "latent+decoder",
}
HELD_OUT_ROW = "Ours - 25 patches, held-out pts"  # the feed-forward network measured as the refined rows are


@dataclass(frozen=True)
class Budget:
    n_shapes: int | None  # test shapes evaluated (None: all)
    # surface samples each way per Metro. 10,000: on the 26 test shapes the 25- and 1-patch rows' means come within
    # ~0.1 % of 30,000 samples' (each shape within 2.2 %) at less than half the time a call
    metro_samples: int
    mesh_points: int  # vertices of the generated grid mesh for Metro
    psr_depth: int
    # test-time refinement steps per shape (RefineConfig.steps). 100: on the 26 CC0 test shapes most of the gain of
    # 200 steps is in by then, at half the cost (benchmarks/refine.png).
    refine_steps: int = 100
    # processes for the surface measurements (PSR, Metro: single-threaded C++, so one process per core pays);
    # None: one per CPU core, at most 8. The figures do not depend on it (every measurement is seeded per shape).
    workers: int | None = None

    @classmethod
    def of(cls, quick: bool) -> Budget:
        return cls(4, 5_000, 2_500, 6, 20) if quick else cls(None, 10_000, 10_000, 8)


def _metro(V, F, gt, budget: Budget, seed: int) -> tuple[float, float]:
    res = metro_distance(V, F, gt[0], gt[1], n_samples=budget.metro_samples, seed=seed)
    return res.mean, res.max


def _surface_job(model, cfg, x: torch.Tensor, i: int, dataset, budget: Budget) -> tuple | None:
    """What Metro measures for this model and shape, as a job for :func:`_surface_metro`: the generated mesh, or
    the Points baseline + normals' predicted oriented points for PSR; None for the Points baseline without normals."""
    if not model.has_surface:
        if not model.has_normals:
            return None
        out = model(x)[0].cpu().numpy()
        normals = out[:, 3:] / np.linalg.norm(out[:, 3:], axis=1, keepdims=True).clip(1e-12)
        return "psr", out[:, :3], normals, dataset.ground_truth_mesh(i), budget, i
    mesh = model.generate_mesh(model.encode(x), budget.mesh_points)
    return "mesh", mesh.vertices, mesh.faces, dataset.ground_truth_mesh(i), budget, i


def _surface_metro(job: tuple) -> tuple[float, float]:
    """Metro (mean, max) of one job to its ground-truth mesh: ("mesh", V, F, ...), ("psr", points, normals, ...) --
    screened Poisson with tangent-plane augmentation first, the baseline's route -- or ("oracle", points,
    normals, ...), PSR of ground-truth oriented points. A top-level function, so worker processes can run it."""
    kind, a, b, gt, budget, seed = job
    if kind == "psr":
        a, b = psr_mesh_from_points(a, b, augment=True, seed=seed, depth=budget.psr_depth)
    elif kind == "oracle":
        a, b = oracle_psr(a, b, n_points=None, seed=seed, depth=budget.psr_depth)
    return _metro(a, b, gt, budget, seed)


@contextlib.contextmanager
def surface_workers(budget: Budget):
    """A ``map`` for :func:`_surface_metro` jobs over ``budget.workers`` processes, or the built-in ``map`` for one
    worker. Spawned, not forked: no copy of a running torch's threads, and the workers are this process's own
    children, so their CPU time counts in the parent's ``RUSAGE_CHILDREN`` (what a kept result records)."""
    workers = budget.workers or min(os.cpu_count() or 1, 8)
    if workers <= 1:
        yield map
        return

    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield lambda fn, jobs: pool.map(fn, jobs, chunksize=1)


def _mean_metro(results) -> tuple[float | None, float | None]:
    results = list(results)
    if not results:
        return None, None
    return float(np.mean([m[0] for m in results])), float(np.mean([m[1] for m in results]))


@torch.no_grad()
def table_row(
    path: Path,
    dataset,
    budget: Budget,
    progress: bool = False,
    metro: bool = True,
    device: str | torch.device = "cpu",
    pmap=map,
) -> dict:
    """One checkpoint's row of a table: the mean over shapes of each shape's Chamfer and F-score
    (:func:`atlasnet_lib.evaluation.evaluate`, one shape at a time) and Metro (mean, max) to the true meshes, with
    the network on ``device``; ``pmap`` runs the surface measurements (e.g. :func:`surface_workers`)."""
    model = load(path, device)
    n = len(dataset) if budget.n_shapes is None else min(budget.n_shapes, len(dataset))
    measured = evaluate(model, dataset, device=device, n_shapes=n, batch_size=1, progress=progress)
    jobs = []
    for i in tqdm(range(n if metro else 0), desc=f"{path.stem}: meshes", disable=not progress, leave=False):
        item = dataset[i]
        x = model.batch_inputs({k: v[None] for k, v in item.items() if isinstance(v, torch.Tensor)}, device)
        job = _surface_job(model, model.cfg, x, i, dataset, budget)
        if job is not None:
            jobs.append(job)
    metro_mean, metro_max = _mean_metro(pmap(_surface_metro, jobs))
    return {
        "chamfer": float(np.mean(measured["per_shape"]["chamfer"])),
        "fscore": float(np.mean(measured["per_shape"]["fscore"])),
        "metro_mean": metro_mean,
        "metro_max": metro_max,
        "n_shapes": n,
    }


def refined_rows(
    path: Path,
    dataset,
    budget: Budget,
    progress: bool = False,
    metro: bool = True,
    device: str | torch.device = "cpu",
    pmap=map,
) -> dict:
    """Table 1's refinement rows for one checkpoint: each test shape's code (then code + a decoder copy) refined to
    the encoder's 2,500 input points, then measured against 2,500 *held-out* points of the shape
    (``held_out_points``) -- the refined network has seen the input points, so measuring on them would flatter it.
    The feed-forward network measured the same way is the ``HELD_OUT_ROW``. Metro is to the true mesh, as above;
    ``seconds``: the refinement's wall time per shape, all shapes refined together (:func:`~atlasnet_lib.refine.
    refine_many`). The network (and the refinement) runs on ``device``."""
    model = load(path, device)
    n = len(dataset) if budget.n_shapes is None else min(budget.n_shapes, len(dataset))
    variants = {
        HELD_OUT_ROW: RefineConfig(steps=0),
        **{row: RefineConfig(steps=budget.refine_steps, what=what) for row, what in REFINED_ROWS.items()},
    }
    points = torch.stack([dataset[i]["points"] for i in range(n)])
    acc = {row: {"chamfer": [], "fscore": [], "seconds": []} for row in variants}
    metro_of = {}
    for row, config in variants.items():
        # all shapes at once (refine_many: each refined as alone, the network calls shared)
        refined = refine_many(model, points, config, progress=progress and config.steps > 0)
        jobs = []
        for i, r in enumerate(tqdm(refined, desc=f"{path.stem}: {row}", disable=not progress, leave=False)):
            held = torch.from_numpy(dataset.held_out_points(i))[None].to(device)
            res = chamfer_distance(r.points()[None], held)
            a = acc[row]
            a["chamfer"].append(res.loss.item())
            a["fscore"].append(fscore(res.dist_xy, res.dist_yx).item())
            a["seconds"].append(r.seconds if config.steps else 0.0)
            if metro:
                mesh = r.mesh(budget.mesh_points)
                jobs.append(("mesh", mesh.vertices, mesh.faces, dataset.ground_truth_mesh(i), budget, i))
        metro_of[row] = _mean_metro(pmap(_surface_metro, jobs))
    return {
        row: {k: float(np.mean(v)) for k, v in a.items()}
        | dict(zip(("metro_mean", "metro_max"), metro_of[row]))
        | {"n_shapes": n}
        for row, a in acc.items()
    }


@functools.lru_cache(maxsize=1)
def _oracle_code() -> tuple[bytes, list[str]]:
    """What measures an oracle job: the source of the functions that do and the versions of the libraries they
    call (read once per process, not once per job)."""
    source = "".join(
        inspect.getsource(fn)
        for fn in (_surface_metro, _metro, metrics.oracle_psr, metrics.metro_distance, poisson.poisson_reconstruct)
    )
    return source.encode(), [importlib.metadata.version(p) for p in ("pymeshlab", "libigl", "trimesh", "numpy")]


def _oracle_key(job: tuple) -> str:
    """Content address of one oracle job: the bytes of its points, normals and ground-truth mesh, the budget numbers
    it reads and :func:`_oracle_code` -- so editing PSR or Metro, or another pymeshlab, never reads back a value the
    current code would not compute."""
    kind, points, normals, (V, F), budget, seed = job
    source, versions = _oracle_code()
    h = hashlib.sha256(kind.encode())
    h.update(source)
    h.update(repr((versions, budget.psr_depth, budget.metro_samples, int(seed))).encode())
    for a in (points, normals, V, F):
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:40]


def oracle_metro(jobs: list[tuple], pmap=map, cache: str | os.PathLike | None = None) -> tuple[list, int]:
    """(Metro (mean, max) of each oracle job, how many came from ``cache``). The oracle rows depend on the data
    alone (PSR of the ground truth's own points against its mesh), not on any network, yet cost over a quarter
    of Table 1's work (PSR on 30,000 points per shape); so each job's result is kept in ``cache`` under
    :func:`_oracle_key` (one small JSON per job, written atomically) and measured only when its key is new."""
    if cache is None:
        return list(pmap(_surface_metro, jobs)), 0
    cache = Path(cache)
    keys = [_oracle_key(job) for job in jobs]
    found = {}
    for key in keys:
        path = cache / f"{key}.json"
        if path.is_file():
            try:
                found[key] = tuple(float(v) for v in json.loads(path.read_text())["metro"])
            except (ValueError, KeyError, TypeError) as err:
                raise ValueError(f"{path}: not an oracle Metro record ({err}); delete it to measure again") from None
    todo = [(key, job) for key, job in zip(keys, jobs) if key not in found]
    for (key, _), result in zip(todo, pmap(_surface_metro, [job for _, job in todo])):
        text = json.dumps({"metro": list(result)})
        atomic_write(cache / f"{key}.json", lambda tmp: Path(tmp).write_text(text))
        found[key] = result
    return [found[key] for key in keys], len(jobs) - len(todo)


def _oracles(dataset, budget: Budget, progress: bool, pmap=map, cache: str | os.PathLike | None = None) -> dict:
    n = len(dataset) if budget.n_shapes is None else min(budget.n_shapes, len(dataset))
    cd, jobs2500, jobs_all = [], [], []
    for i in tqdm(range(n), desc="oracles", disable=not progress, leave=False):
        dataset.set_epoch(0)
        eval_points = dataset[i]["points"]
        dataset.set_epoch(1)  # an independent draw of 2500 ground-truth points with normals
        item = dataset[i]
        dataset.set_epoch(0)
        cd.append(chamfer_distance(item["points"][None], eval_points[None]).loss.item())
        gt = dataset.ground_truth_mesh(i)
        jobs2500.append(("oracle", item["points"].cpu().numpy(), item["normals"].cpu().numpy(), gt, budget, i))
        points, normals = dataset.raw_cloud(i)
        center, scale = dataset.normalization_of(i)
        jobs_all.append(("oracle", (points - center) / scale, normals, gt, budget, i))
    (m2500, cached2500), (m_all, cached_all) = (oracle_metro(jobs, pmap, cache) for jobs in (jobs2500, jobs_all))
    return {
        "Oracle 2500 pts": {
            "chamfer": float(np.mean(cd)),
            "metro_mean": _mean_metro(m2500)[0],
            "n_shapes": n,
            "metro_cached": cached2500,
        },
        "Oracle 125K pts": {
            "chamfer": None,
            "metro_mean": _mean_metro(m_all)[0],
            "n_shapes": n,
            "metro_cached": cached_all,
        },
    }


def checkpoint_path(checkpoints: Checkpoints, name: str) -> Path:
    return Path(checkpoints(name)) if callable(checkpoints) else Path(checkpoints) / f"{name}.pt"


def table1(
    budget: Budget,
    checkpoints: Checkpoints,
    progress: bool = True,
    refined: bool = True,
    device: str | torch.device = "cpu",
    oracle_cache: str | os.PathLike | None = "default",
) -> dict:
    """Table 1's rows on the CC0 test split, the networks on ``device``; ``refined``: with the test-time refinement
    rows (:func:`refined_rows`). ``oracle_cache``: the folder of the oracle rows' per-shape Metro values
    (:func:`oracle_metro`; "default": ``$ATLASNET_CACHE/oracles``, None: always recomputed)."""
    preprocess_objects()
    test = ShapeNetDataset(split="test", n_points=2500)
    cache = cache_root() / "oracles" if oracle_cache == "default" else oracle_cache
    with surface_workers(budget) as pmap:
        rows = _oracles(test, budget, progress, pmap, cache)
        for row, name in TABLE1_CHECKPOINTS.items():
            rows[row] = table_row(checkpoint_path(checkpoints, name), test, budget, progress, device=device, pmap=pmap)
        if refined:
            rows.update(
                refined_rows(
                    checkpoint_path(checkpoints, TABLE1_CHECKPOINTS["Ours - 25 patches"]),
                    test,
                    budget,
                    progress,
                    device=device,
                    pmap=pmap,
                )
            )
    return rows


def faust_table(
    budget: Budget, checkpoints: Checkpoints, progress: bool = True, dataset=None, device: str | torch.device = "cpu"
) -> dict:
    """The supplementary FAUST table on ``dataset`` (default: the 50 anny test bodies; or e.g.
    ``FaustDataset(root, split="test")`` for the real FAUST registrations)."""
    test = HumansDataset(split="test", n_points=2500) if dataset is None else dataset
    with surface_workers(budget) as pmap:
        return {
            row: table_row(checkpoint_path(checkpoints, name), test, budget, progress, device=device, pmap=pmap)
            for row, name in FAUST_CHECKPOINTS.items()
        }


def table2(category: str, checkpoints: Checkpoints, progress: bool = True, device: str | torch.device = "cpu") -> dict:
    """Leave-one-category-out (Table 2): CD of the models trained on every category ("All") and on every category
    but ``category`` ("LOO"), on ``category``'s test shapes -- the same shapes for both, so the rows compare.
    The LOO checkpoints are ``<name>_no_<category>`` (scripts/train_checkpoints.py). Chamfer only, so no budget."""
    preprocess_objects()
    test = ShapeNetDataset(split="test", categories=[category], n_points=2500)
    if len(test) == 0:
        raise ValueError(f"table2: no test shapes of category {category!r}")
    budget = Budget(None, 0, 0, 0)
    rows = {}
    for label, suffix in (("LOO", f"_no_{category}"), ("All", "")):
        for column, name in TABLE2_COLUMNS.items():
            res = table_row(
                checkpoint_path(checkpoints, name + suffix), test, budget, progress, metro=False, device=device
            )
            rows.setdefault(label, {})[column] = res
    return rows


@torch.no_grad()
def table3(
    checkpoints: Checkpoints,
    n_points: int = 1024,
    n_shapes: int | None = None,
    progress: bool = True,
    device: str | torch.device = "cpu",
) -> dict:
    """Single-view reconstruction per category (Table 3): Chamfer x1e3 on ``n_points`` points after aligning the
    prediction to the ground truth by ICP over similarity transforms (the paper's protocol), for the single-view
    Points baseline and AtlasNet (25 patches, frozen auto-encoder decoder). Each test shape is seen through its
    first render. Returns {column: {category: mean CD}} with a category-wise "mean"."""
    preprocess_objects()
    test = ShapeNetDataset(split="test", n_points=2500)
    n = len(test) if n_shapes is None else min(n_shapes, len(test))
    out = {}
    for column, name in (("Points baseline", "svr_points"), ("Ours - 25 patches", "svr_25patches")):
        model = load(checkpoint_path(checkpoints, name), device)
        per_cat: dict[str, list[float]] = {}
        before = []
        for i in tqdm(range(n), desc=name, disable=not progress, leave=False):
            item = test[i]
            batch = {k: v[None] for k, v in item.items() if isinstance(v, torch.Tensor)}
            pred = model.predict(model.batch_inputs(batch, device))
            pred = subsample(pred[0, :, :3].cpu().numpy(), n_points, seed=i)
            gt = subsample(item["points"].cpu().numpy(), n_points, seed=i + 1)
            aligned, _ = icp_similarity(pred, gt)
            gt_t = torch.from_numpy(gt)[None].float()
            before.append(chamfer_distance(torch.from_numpy(pred)[None].float(), gt_t).loss.item())
            cd = chamfer_distance(torch.from_numpy(aligned)[None].float(), gt_t)
            per_cat.setdefault(item["category"], []).append(cd.loss.item())
        means = {c: float(np.mean(v)) for c, v in sorted(per_cat.items())}
        means["mean"] = float(np.mean(list(means.values())))
        means["shape_mean_before_icp"] = float(np.mean(before))  # how much ICP changes the figure
        out[column] = means
    return out


def claims(t1: dict | None = None, faust: dict | None = None, t2: dict | None = None) -> dict[str, bool]:
    """The paper's claims, checked on our numbers (Chamfer; lower is better): {claim: holds}, for whichever of
    Table 1, the FAUST table and Table 2 (leave-one-category-out) are given."""
    checked = {}
    if t1 is not None:
        cd = {k: v["chamfer"] for k, v in t1.items()}
        checked.update(
            {
                "25 patches beat the Points baseline (CD)": cd["Ours - 25 patches"] < cd["Points baseline"],
                "more patches are no worse (CD: 25 <= 5 <= 1)": cd["Ours - 25 patches"]
                <= cd["Ours - 5 patches"]
                <= cd["Ours - 1 patch"],
                "1 sphere beats 1 patch (CD)": cd["Ours - 1 sphere"] < cd["Ours - 1 patch"],
                "predicting normals worsens the baseline's CD": cd["Points baseline + normals"]
                >= cd["Points baseline"],
            }
        )
        if all(row in cd for row in (HELD_OUT_ROW, *REFINED_ROWS)):
            latent, decoder = (cd[row] for row in REFINED_ROWS)
            checked["test-time refinement lowers the 25-patch CD (held-out points): latent, then + decoder"] = (
                decoder < latent < cd[HELD_OUT_ROW]
            )
    if faust is not None:
        checked["FAUST: 25 patches no worse than the sphere (CD)"] = (
            faust["25 patches"]["chamfer"] <= faust["1 Sphere"]["chamfer"]
        )
    if t2 is not None:
        loo, every = ({column: r["chamfer"] for column, r in t2[label].items()} for label in ("LOO", "All"))
        checked.update(
            {
                "every method is worse on the held-out category when it never saw one (LOO > All)": all(
                    loo[c] > every[c] for c in loo
                ),
                "LOO: 25 patches beat the Points baseline": loo["Ours - 25 patches"] < loo["Points baseline"],
                "LOO: 25 patches beat 1 patch": loo["Ours - 25 patches"] < loo["Ours - 1 patch"],
            }
        )
    return checked


def format_claims(checked: dict[str, bool]) -> str:
    """One line per claim of :func:`claims`: ``[holds]`` or ``[FAILS]``, then the claim."""
    return "\n".join(f"  [{'holds' if holds else 'FAILS'}] {claim}" for claim, holds in checked.items())


def _fmt(x, scale, digits=2):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x * scale:.{digits}f}"


def format_table1(t1: dict) -> str:
    extra = [row for row in (HELD_OUT_ROW, *REFINED_ROWS) if row in t1]
    w = max(len(row) for row in (*PAPER_TABLE1, *extra))  # one method column, so every row sits under the header
    lines = [
        "Table 1 analogue (CC0 ShapeNet-lite test split): CD x1e3 on 2500 points, Metro x10, F-score@0.001",
        f"{'method':{w}s} {'CD':>7s} {'paper':>6s} {'Metro':>7s} {'paper':>6s} {'Metro max':>9s} {'F':>6s}",
    ]
    for row, (pcd, pmetro) in PAPER_TABLE1.items():
        r = t1.get(row)
        if r is None:
            lines.append(f"{row:{w}s} {'':>7s} {_fmt(pcd, 1):>6s} {'':>7s} {_fmt(pmetro, 1):>6s}  (not trained here)")
            continue
        lines.append(
            f"{row:{w}s} {_fmt(r['chamfer'], 1e3):>7s} {_fmt(pcd, 1):>6s} {_fmt(r.get('metro_mean'), 10):>7s} "
            f"{_fmt(pmetro, 1):>6s} {_fmt(r.get('metro_max'), 10):>9s} {_fmt(r.get('fscore'), 1):>6s}"
        )
    if extra:
        lines.append("measured on 2,500 held-out points (the refinement fits the encoder's input points):")
    for row in extra:
        r = t1[row]
        lines.append(
            f"{row:{w}s} {_fmt(r['chamfer'], 1e3):>7s} {'':>6s} {_fmt(r.get('metro_mean'), 10):>7s} "
            f"{'':>6s} {_fmt(r.get('metro_max'), 10):>9s} {_fmt(r.get('fscore'), 1):>6s}"
        )
    return "\n".join(lines)


def format_faust(faust: dict) -> str:
    n = next(iter(faust.values()))["n_shapes"]
    lines = [
        f"FAUST analogue ({n} test bodies): CD x1e4, Metro x10",
        f"{'method':28s} {'CD':>7s} {'paper':>6s} {'Metro':>7s} {'paper':>6s}",
    ]
    for row, (pcd, pmetro) in PAPER_FAUST.items():
        r = faust[row]
        lines.append(
            f"{row:28s} {_fmt(r['chamfer'], 1e4):>7s} {_fmt(pcd, 1):>6s} {_fmt(r['metro_mean'], 10):>7s} "
            f"{_fmt(pmetro, 1):>6s}"
        )
    return "\n".join(lines)


def format_tables(t1: dict, faust: dict) -> str:
    return format_table1(t1) + "\n\n" + format_faust(faust)


def format_table2(t2: dict, category: str) -> str:
    paper = PAPER_TABLE2.get(category)
    n = next(iter(t2["All"].values()))["n_shapes"]
    lines = [
        f"Table 2 analogue: {category} ({n} test shapes), CD x1e3; paper's last column is 125 patches",
        f"{'':5s} {'Points baseline':>16s} {'paper':>6s} {'Ours 1 patch':>13s} {'paper':>6s} "
        f"{'Ours 25 patches':>16s} {'paper':>6s}",
    ]
    for label in ("LOO", "All"):
        r = t2[label]
        p = paper[label] if paper else (None, None, None)
        lines.append(
            f"{label:5s} {_fmt(r['Points baseline']['chamfer'], 1e3):>16s} {_fmt(p[0], 1):>6s} "
            f"{_fmt(r['Ours - 1 patch']['chamfer'], 1e3):>13s} {_fmt(p[1], 1):>6s} "
            f"{_fmt(r['Ours - 25 patches']['chamfer'], 1e3):>16s} {_fmt(p[2], 1):>6s}"
        )
    return "\n".join(lines)


def format_table3(t3: dict) -> str:
    cats = [c for c in next(iter(t3.values())) if c not in ("mean", "shape_mean_before_icp")]
    short = {c: c[:4] for c in cats}
    head = f"{'':22s}" + "".join(f"{short[c]:>6s}" for c in cats) + f"{'mean':>7s}"
    lines = ["Table 3 analogue: single-view CD x1e3 on 1024 points after ICP (similarity), per category", head]
    for column, paper_col in (("Points baseline", 0), ("Ours - 25 patches", 1)):
        r = t3[column]
        lines.append(f"{column:22s}" + "".join(f"{r[c] * 1e3:6.2f}" for c in cats) + f"{r['mean'] * 1e3:7.2f}")
        paper = [PAPER_TABLE3[c][paper_col] for c in cats]  # the paper's mean also has cellphone
        lines.append(f"{'  paper':22s}" + "".join(f"{p:6.2f}" for p in paper) + f"{np.mean(paper):7.2f}")
    lines.append(
        "shape-wise mean without ICP: "
        + ", ".join(f"{c} {r['shape_mean_before_icp'] * 1e3:.2f}" for c, r in t3.items())
    )
    return "\n".join(lines)
