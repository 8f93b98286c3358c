"""atlasnet_lib.paper.reproduce without the evaluation: the claims, their printing, and how checkpoints are located."""

import pytest

from atlasnet_lib.paper import reproduce as rp
from atlasnet_lib.paper import results


def _t2(loo, every):
    columns = ("Points baseline", "Ours - 1 patch", "Ours - 25 patches")
    return {
        label: {c: {"chamfer": v, "n_shapes": 3} for c, v in zip(columns, values)}
        for label, values in (("LOO", loo), ("All", every))
    }


def test_table2_claims_compare_held_out_with_all_categories_and_the_methods():
    checked = rp.claims(t2=_t2(loo=(6.0, 5.0, 4.0), every=(2.0, 2.0, 1.0)))
    assert list(checked.values()) == [True, True, True]
    # LOO better than All for one method; 25 patches behind the baseline when held out
    checked = rp.claims(t2=_t2(loo=(3.0, 5.0, 4.0), every=(2.0, 2.0, 4.5)))
    assert list(checked.values()) == [False, False, True]


def test_claims_checks_only_the_tables_given():
    faust = {"25 patches": {"chamfer": 1.0}, "1 Sphere": {"chamfer": 2.0}}
    assert rp.claims(None, faust) == {"FAUST: 25 patches no worse than the sphere (CD)": True}
    assert rp.claims() == {}


def test_format_claims_prints_one_verdict_per_claim_in_order():
    text = rp.format_claims({"first": True, "second": False})
    assert text.splitlines() == ["  [holds] first", "  [FAILS] second"]


def test_reproduce_locates_every_checkpoint_before_evaluating_from_a_folder(tmp_path):
    (tmp_path / "ae_points.pt").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="missing checkpoints") as info:
        results.reproduce(tmp_path, quick=True, progress=False)
    assert "ae_25patches" in str(info.value) and "humans_sphere" in str(info.value)
    assert "'ae_points'" not in str(info.value)


def test_reproduce_calls_a_checkpoints_function_once_per_name_and_never_divides_it(tmp_path):
    asked = []

    def locate(name):
        asked.append(name)
        return tmp_path / "elsewhere" / f"{name}.pt"

    with pytest.raises(FileNotFoundError, match="elsewhere"):
        results.reproduce(locate, quick=True, progress=False)
    expected = [*rp.TABLE1_CHECKPOINTS.values(), *rp.FAUST_CHECKPOINTS.values()]
    assert asked == expected


def _oracle_jobs(n=2, seed=0):
    import numpy as np
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=3)
    gt = (np.asarray(s.vertices), np.asarray(s.faces))
    rng = np.random.default_rng(seed)
    budget = rp.Budget(None, 2_000, 1_000, 5)
    jobs = []
    for i in range(n):
        g = rng.normal(size=(3_000, 3))
        points = g / np.linalg.norm(g, axis=1, keepdims=True)
        jobs.append(("oracle", points, points.copy(), gt, budget, i))
    return jobs


def test_oracle_metro_measures_new_jobs_once_and_reads_the_same_values_back(tmp_path):
    jobs = _oracle_jobs()
    fresh, cached = rp.oracle_metro(jobs, cache=tmp_path)
    assert cached == 0 and len(list(tmp_path.glob("*.json"))) == 2
    again, cached = rp.oracle_metro(jobs, cache=tmp_path)
    assert cached == 2 and again == fresh  # bit for bit: the JSON keeps every float's digits
    assert fresh == list(rp.oracle_metro(jobs, cache=None)[0])
    assert all(0 < mean < 0.05 for mean, _ in fresh)


def test_oracle_metro_keys_on_the_data_and_the_budget_not_the_job_order(tmp_path):
    jobs = _oracle_jobs()
    rp.oracle_metro(jobs, cache=tmp_path)
    assert rp.oracle_metro(jobs[::-1], cache=tmp_path)[1] == 2
    moved = [(k, p + 1e-9, n, gt, b, s) for k, p, n, gt, b, s in jobs[:1]]  # other points: another key
    assert rp.oracle_metro(moved, cache=tmp_path)[1] == 0
    deeper = [(k, p, n, gt, rp.Budget(None, 2_000, 1_000, 6), s) for k, p, n, gt, b, s in jobs[:1]]
    assert rp.oracle_metro(deeper, cache=tmp_path)[1] == 0


def test_oracle_metro_names_a_damaged_cache_file(tmp_path):
    jobs = _oracle_jobs(n=1)
    rp.oracle_metro(jobs, cache=tmp_path)
    (path,) = tmp_path.glob("*.json")
    path.write_text("{not json")
    with pytest.raises(ValueError, match=path.name):
        rp.oracle_metro(jobs, cache=tmp_path)
