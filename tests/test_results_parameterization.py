"""Notebook 06's kept test-set study (atlasnet_lib.paper.results.distortion_study): quick mode computes the rows the
notebook reads and keeps nothing; a kept result reads back exactly (the same printed table); and SLIM's
per-iteration energy is the E_d that ``distortion`` measures."""

import json

import numpy as np
import pytest

from atlasnet_lib import parameterization as P
from atlasnet_lib.paper import distortion_study as D

# what notebook 06 reads of each row (cell 25's boxplots, D.format_distortion_study in cell 24)
NOTEBOOK_READS = {f"{name}_{m}" for name in P.LAYOUT_LABELS for m in ("E_a", "E_s")} | {
    "category",
    "name",
    "degenerate",
    "atlasnet_charts",
    "xatlas_charts",
    "xatlas_mirrored",
    "xatlas_folded",
    "slim_utilization",
    "xatlas_utilization",
    "slim_seconds",
}


def _check_rows(rows, names):
    assert [r["name"] for r in rows] == names
    for r in rows:
        assert NOTEBOOK_READS <= set(r)
        assert all(isinstance(v, int | float | str) and not isinstance(v, bool) for v in r.values()), r
        assert r["atlasnet_charts"] == 25 and r["degenerate"] == 0
        assert 1 <= r["slim_E_a"] < r["atlasnet_E_a"] and 1 <= r["slim_E_s"] < r["atlasnet_E_s"]
        assert r["atlasnet_scaled_E_s"] == pytest.approx(r["atlasnet_E_s"], rel=1e-9)  # a scale per chart
    json.dumps(rows)  # what the kept JSON holds


@pytest.mark.checkout
def test_quick_computes_the_rows_the_notebook_reads_and_keeps_nothing(tmp_path, monkeypatch):
    from atlasnet_lib.data import ShapeNetDataset
    from atlasnet_lib.paper import results
    from atlasnet_lib.paper.notebook import LAPTOP_DIR

    if not (LAPTOP_DIR / "ae_25patches.pt").is_file():
        pytest.skip("checkpoint ae_25patches not trained")
    monkeypatch.setenv("ATLASNET_RESULTS", str(tmp_path))
    monkeypatch.delenv("ATLASNET_RECOMPUTE", raising=False)
    names = [r.name for r in ShapeNetDataset(split="test").records]

    quick = results.distortion_study(quick=True, progress=False)
    assert not quick.read_back and quick.path is None and list(tmp_path.iterdir()) == []
    assert "(quick mode), not kept" in quick.note
    _check_rows(quick.value, names[:4])
    assert D.format_distortion_study(quick.value).startswith("4 shapes, 0 degenerate 3D triangles")

    # kept: with the notebook's settings (the study itself stands in: it is run above), then read back exactly
    calls = []

    def study(model, dataset, resolution, max_iterations, shapes=None, progress=None):
        calls.append((model.cfg.n_patches, len(dataset), resolution, max_iterations, shapes))
        return quick.value

    monkeypatch.setattr(D, "distortion_study", study)
    computed = results.distortion_study(quick=False, progress=False)
    assert calls == [(25, len(names), 20, 100, None)]
    assert not computed.read_back and [p.name for p in tmp_path.iterdir()] == ["distortion_study.json"]
    again = results.distortion_study(quick=False, progress=False)
    assert len(calls) == 1 and again.read_back and "ATLASNET_RECOMPUTE=distortion_study" in again.note
    assert again.value == quick.value
    assert D.format_distortion_study(again.value) == D.format_distortion_study(quick.value)
    assert not results.distortion_study(quick=False, progress=False, force=True).read_back and len(calls) == 2


def test_slim_measures_each_iteration_with_the_E_d_of_distortion():
    rng = np.random.default_rng(0)
    n = 7
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    UV = np.stack([u.ravel(), v.ravel()], 1)
    V = np.column_stack([UV * [1.3, 0.7], 0.3 * np.sin(3 * UV[:, 0]) * UV[:, 1]])
    V += 0.01 * rng.standard_normal(V.shape)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    # one degenerate 3D triangle (left out of both) and one collapsed UV triangle (counted, left out of the mean)
    V = np.vstack([V, V[0], V[0] + [1e-9, 0, 0], V[0] + [2e-9, 0, 0], V[1], V[n + 3], V[2 * n + 1]])
    UV = np.vstack([UV, [[0.1, 0.1], [0.2, 0.1], [0.1, 0.2]], [[0.5, 0.5], [0.5, 0.5], [0.5, 0.5]]])
    F = np.vstack([F, [n * n, n * n + 1, n * n + 2], [n * n + 3, n * n + 4, n * n + 5]])
    moved = UV * 3.0 + rng.normal(0, 0.002, UV.shape)
    moved[-3:] = moved[-3]  # still collapsed
    for uv in (UV, moved):
        d = P.distortion(V, F, uv)
        assert d.n_degenerate == 1 and d.n_collapsed == 1
        assert P._dirichlet_energy(V, F)(uv) == pytest.approx(d.E_d, rel=1e-13)


@pytest.mark.checkout
@pytest.mark.parametrize("quick", [False, True])
def test_the_kept_study_runs_with_the_notebooks_settings(quick):
    """Notebook 06 sets SET_RES and MAX_ITER (cell 13 uses them too) and reads the kept study, which runs with
    StudySettings.of(quick): the two must agree."""
    import ast

    import nbformat

    from atlasnet_lib.checkout import REPO

    nb = nbformat.read(REPO / "notebooks" / "06_parameterization.ipynb", as_version=4)
    found = {}
    for cell in nb.cells:
        if cell.cell_type == "code":
            for node in ast.parse(cell.source).body:
                if isinstance(node, ast.Assign) and [getattr(t, "id", None) for t in node.targets] in (
                    ["SET_RES"],
                    ["MAX_ITER"],
                ):
                    found[node.targets[0].id] = eval(
                        compile(ast.Expression(node.value), "<cell>", "eval"), {"QUICK": quick}
                    )
    settings = D.StudySettings.of(quick)
    assert found == {"SET_RES": settings.resolution, "MAX_ITER": settings.max_iterations}
    assert settings.shapes == (tuple(range(4)) if quick else None)
