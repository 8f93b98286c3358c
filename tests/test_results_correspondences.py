"""Notebook 05's kept correspondence benchmark (atlasnet_lib.paper.results.correspondences): what the notebook reads is
there, summarised exactly as from the full benchmark, and quick mode keeps nothing."""

import numpy as np
import pytest
import torch
from helpers import MeshCopies

from atlasnet_lib import correspondences as C
from atlasnet_lib.config import preset
from atlasnet_lib.models import build_model
from atlasnet_lib.paper import correspondence_benchmark as B

# what notebook 05 reads of the kept value (cells 13-25)
NOTEBOOK_READS = {
    "pairs",
    "bodies",
    "n_vertices",
    "body_scale",
    "methods",
    "radii_cm",
    "within",
    "within_by_area",
    "per_pair_cm",
    "per_vertex_cm",
    "floor_cm",
    "body_fit_cm",
    "first_pair_areas",
}
SUMMARY_FIELDS = {
    "mean",
    "median",
    "p90",
    "p95",
    "pair_best",
    "pair_median",
    "pair_worst",
    "weighted_mean",
    "within_5cm",
    "within_10cm",
    "mean_units",
}
TINY = B.BenchmarkSettings(n_pairs=2, n_atlas_points=400, icp_points=300, refine_steps=2)


def _model():
    torch.manual_seed(0)
    return build_model(preset("laptop", latent_dim=32, decoder_widths=(32, 32), n_patches=4)).eval()


def _check_readable(value, n_pairs, n_vertices):
    """The kept value has what the notebook reads, with the shapes it draws."""
    assert NOTEBOOK_READS <= set(value)
    assert len(value["pairs"]) == n_pairs and value["n_vertices"] == n_vertices
    methods = list(value["methods"])
    assert methods[-2:] == ["NN, no alignment", "NN after ICP"]
    for k in methods:
        assert SUMMARY_FIELDS <= set(value["methods"][k])
        assert value["within"][k].shape == value["within_by_area"][k].shape == value["radii_cm"].shape
        assert value["per_pair_cm"][k].shape == (n_pairs,)
        assert value["per_vertex_cm"][k].shape == (n_vertices,) and value["per_vertex_cm"][k].dtype == np.float32
    for k, fit in value["body_fit_cm"].items():
        assert fit.shape == (len(value["bodies"]),) and k in value["floor_cm"]
    assert value["first_pair_areas"].shape == (n_vertices,)


def test_the_summary_is_what_the_full_benchmark_gives():
    data, model = MeshCopies(scale_step=0.1), _model()
    value = B.human_benchmark(data, {"net": model}, TINY, refine="net", progress=False)
    n_vertices = len(data.V[0])
    _check_readable(value, 2, n_vertices)
    assert list(value["methods"])[:3] == ["net", "net + snap", "net, refined"]
    assert value["pairs"] == [list(p) for p in C.random_pairs(len(data), 2, seed=0)]

    # the same numbers as from the full per-vertex errors, the way the notebook computed them before
    from atlasnet_lib.refine import RefineConfig

    bench = B.correspondence_benchmark(
        data,
        value["pairs"],
        {"net": model, "net, refined": model},
        n_atlas_points=400,
        icp_points=300,
        progress=False,
        refinements={"net, refined": RefineConfig(steps=2, what="latent+decoder")},
    )
    area = bench["area_weights"]
    for k, e in bench["errors"].items():
        cm = e * bench["scale"][:, None] * 100
        s = value["methods"][k]
        assert {f: s[f] for f in C.error_summary(cm, area)} == C.error_summary(cm, area)
        assert [s["within_5cm"], s["within_10cm"]] == list(C.fraction_within(cm, [5, 10]))
        assert s["mean_units"] == C.error_summary(e)["mean"]
        np.testing.assert_array_equal(value["within_by_area"][k], C.fraction_within(cm, value["radii_cm"], area))
        np.testing.assert_array_equal(value["per_pair_cm"][k], cm.mean(1))
        np.testing.assert_allclose(value["per_vertex_cm"][k], cm.mean(0), rtol=1e-6)
    for k, d in bench["surface_distance"].items():
        assert value["floor_cm"][k] == (d * bench["body_scale"][:, None] * 100).mean()
    np.testing.assert_array_equal(value["first_pair_areas"], area[0])
    with pytest.raises(ValueError, match="no model 'other' to refine"):
        B.human_benchmark(data, {"net": model}, TINY, refine="other", progress=False)


@pytest.mark.checkout
def test_quick_keeps_nothing_and_a_kept_result_reads_back_the_same(tmp_path, monkeypatch):
    from atlasnet_lib.paper import results
    from atlasnet_lib.paper.notebook import LAPTOP_DIR

    missing = [n for n in results.CORRESPONDENCE_CHECKPOINTS.values() if not (LAPTOP_DIR / f"{n}.pt").is_file()]
    if missing:
        pytest.skip(f"checkpoints not trained: {missing}")
    monkeypatch.setenv("ATLASNET_RESULTS", str(tmp_path))
    monkeypatch.delenv("ATLASNET_RECOMPUTE", raising=False)
    monkeypatch.setattr(B.BenchmarkSettings, "of", classmethod(lambda cls, quick: TINY))

    real, calls, known = B.human_benchmark, [], []

    def benchmark(*args, **kwargs):  # the real one, once
        calls.append(1)
        return known[0] if known else real(*args, **kwargs)

    monkeypatch.setattr(B, "human_benchmark", benchmark)
    quick = results.correspondences(quick=True, progress=False)
    assert not quick.read_back and quick.path is None and list(tmp_path.iterdir()) == []
    assert "(quick mode), not kept" in quick.note
    _check_readable(quick.value, 2, quick.value["n_vertices"])
    assert "1 ref. human, refined, template vertices" in quick.value["methods"]

    # kept (the quick value again, not recomputed: the benchmark itself is tested above), then read back
    known.append(quick.value)
    computed = results.correspondences(quick=False, progress=False)
    assert not computed.read_back and sorted(p.name for p in tmp_path.iterdir()) == [
        "correspondences.json",
        "correspondences.npz",
    ]
    again = results.correspondences(quick=False, progress=False)
    assert len(calls) == 2 and again.read_back and "ATLASNET_RECOMPUTE=correspondences" in again.note
    _check_readable(again.value, 2, quick.value["n_vertices"])
    assert again.value["methods"] == quick.value["methods"] and again.value["pairs"] == quick.value["pairs"]
    assert again.value["bodies"] == quick.value["bodies"]
    for field in ("per_vertex_cm", "per_pair_cm", "within", "within_by_area", "body_fit_cm"):
        for k, array in quick.value[field].items():
            np.testing.assert_array_equal(again.value[field][k], array)
