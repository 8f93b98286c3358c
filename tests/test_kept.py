"""Kept results (atlasnet_lib.paper.kept): read back when what they depend on is unchanged, computed anew when not."""

import importlib.util
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from atlasnet_lib.paper import kept as K


@dataclass(frozen=True)
class Budget:
    shapes: int
    samples: int


def _module(tmp_path, name: str, text: str):
    path = tmp_path / f"{name}.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Counter:
    def __init__(self):
        self.calls = 0

    def __call__(self):
        self.calls += 1
        return {"chamfer": 1.5 + self.calls, "rows": [1, 2], "errors": np.arange(6, dtype=np.float32).reshape(2, 3)}


@pytest.fixture
def setup(tmp_path, monkeypatch):
    monkeypatch.delenv("ATLASNET_RECOMPUTE", raising=False)
    checkpoint = tmp_path / "net.pt"
    checkpoint.write_bytes(b"weights v1")
    code = _module(tmp_path, "measure_v1", 'def measure(x):\n    """Doc."""\n    return x + 1\n')
    depends = {"checkpoints": {"net": checkpoint}, "budget": Budget(26, 10_000), "code": [code]}
    return tmp_path, checkpoint, depends


def _keep(folder, compute, depends, **kw):
    return K.keep(
        "table",
        compute,
        depends=depends,
        command="python -m atlasnet_lib.paper results table",
        folder=folder / "results",
        **kw,
    )


def test_an_unchanged_key_reads_the_result_back_without_computing(setup):
    folder, _, depends = setup
    compute = Counter()
    first = _keep(folder, compute, depends)
    second = _keep(folder, compute, depends)
    assert compute.calls == 1 and not first.read_back and second.read_back
    assert second.value["chamfer"] == first.value["chamfer"] == 2.5
    np.testing.assert_array_equal(second.value["errors"], np.arange(6, dtype=np.float32).reshape(2, 3))
    assert second.value["errors"].dtype == np.float32
    assert "read back from results/table.json" in second.note and "ATLASNET_RECOMPUTE=table" in second.note


@pytest.mark.parametrize("change", ["checkpoint", "budget", "source"])
def test_a_changed_checkpoint_budget_or_source_forces_a_recompute(setup, change):
    folder, checkpoint, depends = setup
    compute = Counter()
    _keep(folder, compute, depends)
    if change == "checkpoint":
        checkpoint.write_bytes(b"weights v2")
    elif change == "budget":
        depends = {**depends, "budget": Budget(26, 30_000)}
    else:
        changed = _module(folder, "measure_v2", 'def measure(x):\n    """Doc."""\n    return x + 2\n')
        depends = {**depends, "code": [changed]}
    again = _keep(folder, compute, depends)
    assert compute.calls == 2 and not again.read_back and again.value["chamfer"] == 3.5
    part = {"checkpoint": "checkpoints", "budget": "budget", "source": "code"}[change]
    assert again.why == f"its {part} changed" and f"({again.why})" in again.note
    assert _keep(folder, compute, depends).read_back  # and the new result is the one kept


def test_a_reworded_docstring_or_comment_keeps_the_result(setup):
    folder, _, depends = setup
    compute = Counter()
    _keep(folder, compute, depends)
    reworded = _module(folder, "measure_v3", 'def measure(x):\n    """Other words."""\n    # why\n    return x + 1\n')
    assert _keep(folder, compute, {**depends, "code": [reworded]}).read_back and compute.calls == 1


def test_the_environment_variable_and_force_recompute(setup, monkeypatch):
    folder, _, depends = setup
    compute = Counter()
    _keep(folder, compute, depends)
    monkeypatch.setenv("ATLASNET_RECOMPUTE", "other,table")
    assert not _keep(folder, compute, depends).read_back and compute.calls == 2
    monkeypatch.setenv("ATLASNET_RECOMPUTE", "other")
    assert _keep(folder, compute, depends).read_back
    assert not _keep(folder, compute, depends, force=True).read_back and compute.calls == 3


def test_quick_mode_computes_every_time_and_keeps_nothing(setup):
    folder, _, depends = setup
    compute = Counter()
    for _ in range(2):
        result = _keep(folder, compute, depends, quick=True)
        assert not result.read_back and result.path is None
    assert compute.calls == 2 and not (folder / "results").exists()
    assert "(quick mode), not kept" in result.note


def test_the_record_says_how_to_recompute_and_what_it_cost(setup):
    folder, _, depends = setup
    _keep(folder, Counter(), depends)
    record = json.loads((folder / "results" / "table.json").read_text())
    assert record["command"] == "python -m atlasnet_lib.paper results table"
    assert set(record["parts"]) == {"checkpoints", "budget", "code", "libraries"}
    assert record["cpu_seconds"] >= 0 and (folder / "results" / "table.npz").is_file()


def test_a_damaged_record_is_one_clear_error(setup):
    folder, _, depends = setup
    (folder / "results").mkdir()
    (folder / "results" / "table.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"table.json: not a kept result .*delete it"):
        _keep(folder, Counter(), depends)


def test_what_cannot_be_digested_or_kept_is_an_error(setup, tmp_path):
    folder, _, depends = setup
    with pytest.raises(TypeError, match="digest: no rule for a object"):
        K.digest(object())
    with pytest.raises(FileNotFoundError, match="missing.pt: a kept result depends on this file"):
        K.digest(tmp_path / "missing.pt")
    with pytest.raises(TypeError, match="cannot keep a set"):
        _keep(folder, lambda: {"a": {1, 2}}, depends)
    assert not (folder / "results" / "table.json").exists()


def test_a_dataset_is_keyed_by_its_sources_and_settings(tmp_path):
    import trimesh

    from atlasnet_lib.data.dataset import MeshFolderDataset

    root = tmp_path / "meshes"
    (root / "box").mkdir(parents=True)
    for k in range(5):
        trimesh.creation.box(extents=(1, 1 + k, 2)).export(root / "box" / f"box{k}.obj")
    a = MeshFolderDataset(root, split="train", n_points=100)
    before = K.digest(a)
    assert before == K.digest(MeshFolderDataset(root, split="train", n_points=100))
    assert before != K.digest(MeshFolderDataset(root, split="train", n_points=200))
    mesh = Path(a.records[0].mesh)  # a file of the train split
    mesh.write_text(mesh.read_text() + "\n# edited\n")
    assert before != K.digest(MeshFolderDataset(root, split="train", n_points=100))


def test_results_of_other_checkpoints_never_replace_the_committed_ones(tmp_path, monkeypatch):
    from atlasnet_lib.checkout import LAPTOP_DIR
    from atlasnet_lib.paper import results

    monkeypatch.setenv("ATLASNET_CACHE", str(tmp_path / "cache"))
    assert results._folder({"ae_25patches": LAPTOP_DIR / "ae_25patches.pt"}) == K.results_root()
    assert results._folder({"ae_25patches": tmp_path / "ae_25patches.pt"}) == tmp_path / "cache" / "results"
