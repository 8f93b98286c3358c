"""The expensive results the notebooks show, kept in the clone's ``results/`` (:mod:`atlasnet_lib.paper.kept`).

    python -m atlasnet_lib.paper results [NAME ...] [--recompute]    # compute what is missing or stale (or everything)

Each function returns a :class:`~atlasnet_lib.paper.kept.Kept`: the value, read back when the checkpoints, data, budget
and code it depends on are those it was computed from, else computed now (with a progress bar) and kept. Results
of the committed checkpoints go to ``results/``; of other checkpoints (your own, or retrained ones) to
``$ATLASNET_CACHE/results``, so they never replace the committed ones. Quick mode computes with the small budget
and keeps nothing.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch
from tqdm.auto import tqdm

from .. import api, evaluation, losses, meshing, metrics, models, poisson, refine, templates
from .. import correspondences as corr
from .. import parameterization as P
from ..api import load
from ..checkout import LAPTOP_DIR
from ..checkpoints import load_network, network_record
from ..data import HumansDataset, ShapeNetDataset, preprocess_objects
from ..data.paths import cache_root
from . import correspondence_benchmark as bench
from . import distortion_study as D
from . import kept as K
from . import reproduce as rp
from .notebook.modes import quick_mode

__all__ = ["table1", "faust", "correspondences", "distortion_study", "NAMES", "compute", "reproduce"]

COMMAND = "python -m atlasnet_lib.paper results {}"
NAMES: dict = {}  # name -> the function computing it, with the committed checkpoints by default


def _registered(fn):
    NAMES[fn.__name__] = fn
    return fn


def _code() -> list:
    """The code every kept result runs through -- the networks, their templates, meshing, refinement and the
    measures: a change to any of it (beyond docstrings and comments) recomputes the result."""
    return [evaluation, losses, meshing, metrics, models, poisson, refine, templates, load_network, network_record]


def _table_code() -> list:
    """The functions of :mod:`atlasnet_lib.paper.reproduce` that compute Table 1 and the FAUST table (not the ones that
    print them: a table's layout is no reason to measure again)."""
    return [
        rp.Budget,
        rp.table1,
        rp.faust_table,
        rp._oracles,
        rp.oracle_metro,
        rp.table_row,
        rp.refined_rows,
        rp._surface_job,
        rp._surface_metro,
        rp._metro,
        rp._mean_metro,
        rp.checkpoint_path,
        rp.REFINED_ROWS,
        rp.HELD_OUT_ROW,
        rp.TABLE1_CHECKPOINTS,
        rp.FAUST_CHECKPOINTS,
    ]


def _folder(paths: dict[str, Path]):
    """``results/`` for the committed checkpoints, the cache for any other (see the module docstring)."""
    committed = all(Path(p).resolve().parent == LAPTOP_DIR.resolve() for p in paths.values())
    return K.results_root() if committed else cache_root() / "results"


def _paths(checkpoints, names) -> dict[str, Path]:
    if checkpoints is None:
        checkpoints = LAPTOP_DIR
    paths = {name: Path(rp.checkpoint_path(checkpoints, name)) for name in names}
    missing = {name: str(path) for name, path in paths.items() if not path.is_file()}
    if missing:
        raise FileNotFoundError(f"missing checkpoints: {missing}")
    return paths


@_registered
def table1(
    checkpoints=None, quick: bool | None = None, progress: bool = True, device: str = "cpu", force: bool | None = None
) -> K.Kept:
    """Table 1 (:func:`atlasnet_lib.paper.reproduce.table1`, with the refined rows) of ``checkpoints`` (a folder or a
    name -> path function; default: the committed ones) on the CC0 test split."""
    quick = quick_mode() if quick is None else quick
    budget = rp.Budget.of(quick)
    paths = _paths(checkpoints, [*rp.TABLE1_CHECKPOINTS.values()])
    preprocess_objects()
    test = ShapeNetDataset(split="test", n_points=2500)
    return K.keep(
        "table1",
        lambda: rp.table1(budget, paths.__getitem__, progress, device=device),
        depends={
            "checkpoints": paths,
            "data": test,
            "budget": dataclasses.replace(budget, workers=None),
            "code": [*_code(), *_table_code()],
        },
        command=COMMAND.format("table1"),
        folder=_folder(paths),
        quick=quick,
        force=force,
    )


@_registered
def faust(
    checkpoints=None, quick: bool | None = None, progress: bool = True, device: str = "cpu", force: bool | None = None
) -> K.Kept:
    """The supplementary FAUST table (:func:`atlasnet_lib.paper.reproduce.faust_table`) on the 50 anny test bodies."""
    quick = quick_mode() if quick is None else quick
    budget = rp.Budget.of(quick)
    paths = _paths(checkpoints, [*rp.FAUST_CHECKPOINTS.values()])
    test = HumansDataset(split="test", n_points=2500)
    return K.keep(
        "faust",
        lambda: rp.faust_table(budget, paths.__getitem__, progress, dataset=test, device=device),
        depends={
            "checkpoints": paths,
            "data": test,
            "budget": dataclasses.replace(budget, workers=None),
            "code": [*_code(), *_table_code()],
        },
        command=COMMAND.format("faust"),
        folder=_folder(paths),
        quick=quick,
        force=force,
    )


# Notebook 05: correspondences

# notebook 05's labels of the three body networks, as its benchmark names them
CORRESPONDENCE_CHECKPOINTS = {
    "25 patches": "humans_25patches",
    "1 sphere": "humans_sphere",
    "1 ref. human": "humans_ref_human",
}


@_registered
def correspondences(
    checkpoints=None, quick: bool | None = None, progress: bool = True, device: str = "cpu", force: bool | None = None
) -> K.Kept:
    """Notebook 05's correspondence benchmark (:func:`atlasnet_lib.paper.correspondence_benchmark.human_benchmark`,
    summarised by :func:`~atlasnet_lib.paper.correspondence_benchmark.benchmark_summary`): the three body networks
    and the reference human refined to each body, on 100 ordered pairs of the anny test bodies (quick mode: 6
    pairs, smaller settings)."""
    quick = quick_mode() if quick is None else quick
    settings = bench.BenchmarkSettings.of(quick)
    paths = _paths(checkpoints, [*CORRESPONDENCE_CHECKPOINTS.values()])
    bodies = HumansDataset(split="test")

    def compute():
        networks = {label: api.load(paths[name], device) for label, name in CORRESPONDENCE_CHECKPOINTS.items()}
        return bench.human_benchmark(bodies, networks, settings, refine="1 ref. human", progress=progress)

    return K.keep(
        "correspondences",
        compute,
        depends={
            "checkpoints": paths,
            "data": bodies,
            "settings": settings,
            # what the benchmark runs (not _code(): reproduce and poisson play no part in it)
            "code": [bench, corr, losses, meshing, metrics, models, refine, templates, load_network, network_record],
        },
        command=COMMAND.format("correspondences"),
        folder=_folder(paths),
        quick=quick,
        force=force,
    )


# Notebook 06: parameterization


@_registered
def distortion_study(
    checkpoints=None, quick: bool | None = None, progress: bool = True, force: bool | None = None
) -> K.Kept:
    """Notebook 06's section 5 (:func:`atlasnet_lib.paper.distortion_study.distortion_study`): the atlas of
    ``ae_25patches`` (from ``checkpoints``, a folder or a name -> path function; default: the committed one) on every
    CC0 test shape, measured as decoded, after SLIM and beside xatlas, with the settings of
    :meth:`~atlasnet_lib.paper.distortion_study.StudySettings.of`; the value is the list of rows, one per shape."""
    quick = quick_mode() if quick is None else quick
    settings = D.StudySettings.of(quick)
    paths = _paths(checkpoints, ["ae_25patches"])
    test = ShapeNetDataset(split="test")

    def study():
        return D.distortion_study(
            load(paths["ae_25patches"]),
            test,
            settings.resolution,
            settings.max_iterations,
            shapes=settings.shapes,
            progress=lambda shapes: tqdm(shapes, desc="distortion study", disable=not progress, leave=False),
        )

    return K.keep(
        "distortion_study",
        study,
        depends={"checkpoints": paths, "data": test, "settings": settings, "code": [*_code(), P, D]},
        command=COMMAND.format("distortion_study"),
        folder=_folder(paths),
        quick=quick,
        force=force,
    )


def compute(names: list[str] | None = None, recompute: bool = False, progress: bool = True) -> dict[str, K.Kept]:
    """The kept results ``names`` (default: all of :data:`NAMES`), computed where missing or stale, or all anew
    with ``recompute``; returns {name: Kept}."""
    names = list(NAMES) if not names else names
    unknown = [n for n in names if n not in NAMES]
    if unknown:
        raise ValueError(f"unknown result(s) {unknown}; have {sorted(NAMES)}")
    return {name: NAMES[name](quick=False, progress=progress, force=True if recompute else None) for name in names}


def reproduce(
    checkpoints: rp.Checkpoints, quick: bool = False, progress: bool = True, device: str | torch.device = "cpu"
) -> dict:
    """Table 1 and the FAUST table (:mod:`atlasnet_lib.paper.reproduce`) from ``checkpoints`` (a folder of
    ``<name>.pt`` or a function name -> path), printed beside the paper's numbers with the claims checked; returns the
    tables and the claims. Both tables are kept results (above): read back when nothing they depend on changed."""
    # Every checkpoint located first, by one rule for a folder and a function, so a missing one fails before
    # minutes of evaluation (and a function, e.g. one that retrains, runs once per name).
    paths = _paths(checkpoints, [*rp.TABLE1_CHECKPOINTS.values(), *rp.FAUST_CHECKPOINTS.values()])
    t1, humans = (table(paths.__getitem__, quick, progress, device) for table in (table1, faust))
    print(rp.format_tables(t1.value, humans.value))
    checked = rp.claims(t1.value, humans.value)
    print(rp.format_claims(checked))
    print(t1.note)
    print(humans.note)
    return {"quick": quick, "claims": checked, "table1": t1.value, "faust": humans.value}
