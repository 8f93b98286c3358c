"""Notebook 06's distortion study: the atlas of an auto-encoder on every test shape, measured as decoded, after SLIM
and beside xatlas (paper section 5.3, "Mesh parameterization"). The measures themselves are the library's
(:mod:`atlasnet_lib.parameterization`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..parameterization import LAYOUT_LABELS, parameterize_atlas
from .figures import PAPER_PARAMETERIZATION

__all__ = ["StudySettings", "distortion_study", "format_distortion_study"]


@dataclass(frozen=True)
class StudySettings:
    """What notebook 06's test-set study (:func:`distortion_study`) runs with: ``resolution`` grid vertices per patch
    side, SLIM at most ``max_iterations`` per chart, over ``shapes`` (indices into the test set; None: all)."""

    resolution: int = 20
    max_iterations: int = 100
    shapes: tuple[int, ...] | None = None

    @classmethod
    def of(cls, quick: bool) -> StudySettings:
        """The notebook's settings: 20 x 20 per patch and <= 100 SLIM iterations on all 26 test shapes, or in quick
        mode 12 x 12 and <= 20 on the first 4."""
        return cls(12, 20, tuple(range(4))) if quick else cls()


def distortion_study(
    model, dataset, resolution: int, max_iterations: int = 100, shapes=None, progress=None
) -> list[dict]:
    """Section 5.3's measures over a set of shapes: each shape ``dataset[i]["points"]`` through the auto-encoder
    ``model`` (square patches), decoded on a ``resolution`` x ``resolution`` grid per patch, then
    :func:`parameterize_atlas` (SLIM at most ``max_iterations`` per chart, and xatlas). ``shapes``: indices into
    ``dataset`` (default all); ``progress``: optional wrapper for the shape loop, e.g. ``tqdm.auto.tqdm``.

    One row per shape: ``category``, ``name`` (from ``dataset.records``), ``{layout}_E_a`` and ``{layout}_E_s``
    for each layout of :data:`LAYOUT_LABELS`, ``degenerate`` 3D triangles, ``atlasnet_charts``, ``xatlas_charts``,
    ``xatlas_mirrored`` charts, ``xatlas_folded`` triangles, ``slim_utilization`` / ``xatlas_utilization`` (share
    of the atlas square used) and ``slim_seconds``. Raises RuntimeError if SLIM leaves a flipped triangle (its line
    search should make that impossible); runs on the model's device."""
    if model.cfg.template != "square":
        raise ValueError(
            f"distortion_study needs square patches (UV in the unit square); this model has a "
            f"{model.cfg.template!r} template"
        )
    if resolution < 2:
        raise ValueError(f"resolution must be >= 2 grid vertices per patch side, got {resolution}")
    shapes = range(len(dataset)) if shapes is None else shapes
    n_points = model.cfg.n_patches * resolution**2
    rows = []
    for i in progress(shapes) if progress else shapes:
        mesh = model.generate_mesh(model.encode(dataset[i]["points"]), n_points)
        r = parameterize_atlas(mesh.vertices, mesh.faces, mesh.uv, max_iterations=max_iterations)
        slim, xat = r.distortion["slim"], r.distortion["xatlas"]
        if slim.n_flipped:
            raise RuntimeError(f"shape {i}: SLIM left {slim.n_flipped} flipped triangles")
        record = dataset.records[i]
        rows.append(
            {
                "category": record.category,
                "name": record.name,
                **{f"{k}_{m}": getattr(d, m) for k, d in r.distortion.items() for m in ("E_a", "E_s")},
                "degenerate": r.distortion["atlasnet"].n_degenerate,
                "atlasnet_charts": len(np.unique(r.chart)),
                "xatlas_charts": len(np.unique(r.xatlas[3])),
                "xatlas_mirrored": len(xat.mirrored_charts(r.xatlas[3])),
                "xatlas_folded": xat.n_folded(r.xatlas[3]),
                "slim_utilization": r.utilization["slim"],
                "xatlas_utilization": r.utilization["xatlas"],
                "slim_seconds": r.slim.seconds,
            }
        )
    return rows


def format_distortion_study(rows: list[dict], paper: dict | None = None, labels: dict = LAYOUT_LABELS) -> str:
    """:func:`distortion_study`'s rows as text: totals (degenerate, folded, charts, atlas use), the mean
    E_a and E_s per layout beside the paper's (``paper``: label -> (E_a, E_s), default
    ``figures.PAPER_PARAMETERIZATION``), and the means per category."""
    if not rows:
        raise ValueError("format_distortion_study: no rows (distortion_study of no shapes)")
    if paper is None:
        paper = PAPER_PARAMETERIZATION

    def mean(key):
        return np.mean([r[key] for r in rows])

    lines = [
        f"{len(rows)} shapes, {sum(r['degenerate'] for r in rows)} degenerate 3D triangles in total, 0 flipped after "
        f"SLIM on every shape (asserted), xatlas triangles folded inside a chart: "
        f"{sum(r['xatlas_folded'] for r in rows)}",
        f"xatlas: {mean('xatlas_charts'):.0f} charts per shape on average "
        f"(min {min(r['xatlas_charts'] for r in rows)}, max {max(r['xatlas_charts'] for r in rows)}), "
        f"{np.mean([r['xatlas_mirrored'] / r['xatlas_charts'] for r in rows]):.0%} of them mirrored; AtlasNet: "
        f"{mean('atlasnet_charts'):.0f}. Atlas square used: SLIM + shelf packing {mean('slim_utilization'):.0%}, "
        f"xatlas {mean('xatlas_utilization'):.0%}",
        "",
        f"{'':24s}{'E_a':>8s}{'E_s':>8s}",
    ]
    lines += [f"{'paper, ' + label:24s}{e_a:8.4f}{e_s:8.4f}" for label, (e_a, e_s) in paper.items()]
    lines += [f"{label:24s}{mean(name + '_E_a'):8.4f}{mean(name + '_E_s'):8.4f}" for name, label in labels.items()]
    columns = {
        "atlasnet_E_a": "AtlasNet E_a",
        "atlasnet_E_s": "AtlasNet E_s",
        "slim_E_a": "SLIM E_a",
        "slim_E_s": "SLIM E_s",
        "xatlas_E_s": "xatlas E_s",
    }
    lines += [
        "",
        "per category (mean over its shapes):",
        f"{'category':12s}{'n':>3s}" + "".join(f"{h:>13s}" for h in columns.values()),
    ]
    for cat in sorted({r["category"] for r in rows}):
        sub = [r for r in rows if r["category"] == cat]
        lines.append(f"{cat:12s}{len(sub):3d}" + "".join(f"{np.mean([r[k] for r in sub]):13.4f}" for k in columns))
    return "\n".join(lines)
