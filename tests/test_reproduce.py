"""atlasnet_lib.reproduce without the evaluation: the claims, their printing, and how checkpoints are located."""

import pytest

from atlasnet_lib import reproduce as rp


def _t2(loo, every):
    columns = ("Points baseline", "Ours - 1 patch", "Ours - 25 patches")
    return {label: {c: {"chamfer": v, "n_shapes": 3} for c, v in zip(columns, values)}
            for label, values in (("LOO", loo), ("All", every))}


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
        rp.reproduce(tmp_path, quick=True, progress=False)
    assert "ae_25patches" in str(info.value) and "humans_sphere" in str(info.value)
    assert "'ae_points'" not in str(info.value)


def test_reproduce_calls_a_checkpoints_function_once_per_name_and_never_divides_it(tmp_path):
    asked = []

    def locate(name):
        asked.append(name)
        return tmp_path / "elsewhere" / f"{name}.pt"

    with pytest.raises(FileNotFoundError, match="elsewhere"):
        rp.reproduce(locate, quick=True, progress=False)
    expected = [*rp.TABLE1_CHECKPOINTS.values(), *rp.FAUST_CHECKPOINTS.values()]
    assert asked == expected

