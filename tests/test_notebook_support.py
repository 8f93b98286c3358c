"""The pieces the notebooks stand on: checkpoint lookup, the overlap measure, the Table 2/3 builders and the
notebook-sequence runner (the README's main job)."""

import json
import os
import shlex
import time

import nbformat
import numpy as np
import pytest

from atlasnet_lib.metrics import patch_overlap
from atlasnet_lib.paper.notebook import LAPTOP_DIR, laptop_checkpoint
from atlasnet_lib.paper.notebook.sequence import SequenceError, notebook_paths, run_sequence
from atlasnet_lib.templates import square_grid


@pytest.mark.checkout
def test_laptop_checkpoint_returns_the_committed_file_by_default():
    path = laptop_checkpoint("ae_25patches", retrain=False)
    assert path == LAPTOP_DIR / "ae_25patches.pt" and path.is_file()


@pytest.mark.checkout
def test_laptop_checkpoint_names_the_known_ones_when_unknown():
    with pytest.raises(FileNotFoundError, match="no such laptop checkpoint record; known: .*ae_25patches"):
        laptop_checkpoint("ae_999patches")


def _square(offset, n=20):
    uv, _ = square_grid(n)
    return np.c_[uv + offset, np.zeros(len(uv))], uv


def test_patch_overlap_flags_a_patch_lying_on_another_patch_interior():
    a, uv_a = _square([0.0, 0.0])
    b, uv_b = _square([0.5, 0.0])  # covers the right half of patch 0
    points, uv = np.r_[a, b], np.r_[uv_a, uv_b]
    ids = np.repeat([0, 1], len(a))
    over = patch_overlap(points, ids, uv, radius=0.06)  # grid spacing 1/19
    # points of patch 1 over the interior of patch 0 are flagged; patch 1's far half is not
    above_interior = (b[:, 0] < 0.85) & (b[:, 1] > 0.15) & (b[:, 1] < 0.85)
    assert over[len(a) :][above_interior].all()
    assert not over[len(a) :][b[:, 0] > 1.05].any()


def test_patch_overlap_does_not_count_patches_that_only_touch_along_a_border():
    a, uv_a = _square([0.0, 0.0])
    b, uv_b = _square([1.0, 0.0])  # shares the edge x = 1
    over = patch_overlap(np.r_[a, b], np.repeat([0, 1], len(a)), np.r_[uv_a, uv_b], radius=0.06)
    assert not over.any()


def test_patch_overlap_rejects_mismatched_shapes():
    a, uv = _square([0.0, 0.0])
    with pytest.raises(ValueError, match=r"expected patch_ids \[400\] and uv \[400, 2\]"):
        patch_overlap(a, np.zeros(10), uv, radius=0.1)


@pytest.mark.checkout
def test_table3_reports_every_category_seen_and_their_mean():
    from atlasnet_lib.paper.reproduce import format_table3, table3

    t3 = table3(LAPTOP_DIR, n_shapes=3, progress=False)
    for column in ("Points baseline", "Ours - 25 patches"):
        cats = {k: v for k, v in t3[column].items() if k not in ("mean", "shape_mean_before_icp")}
        assert cats and all(v > 0 for v in cats.values())
        assert t3[column]["mean"] == pytest.approx(np.mean(list(cats.values())))
    assert "paper" in format_table3(t3)


def _notebook(path, source):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(source)]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)


@pytest.mark.checkout
def test_notebook_paths_are_the_numbered_sequence_in_order():
    names = [p.name for p in notebook_paths()]
    assert names == sorted(names) and names[0].startswith("00_") and all(n[:2].isdigit() for n in names)
    with pytest.raises(ValueError, match="no notebook matches"):
        notebook_paths(["99"])


@pytest.mark.slow
def test_run_sequence_writes_executed_notebooks_figures_and_summary(tmp_path):
    src = tmp_path / "nbs"
    src.mkdir()
    _notebook(
        src / "00_plot.ipynb",
        "import os\nimport matplotlib.pyplot as plt\nplt.plot([0, 1]); plt.show()\n"
        "print(os.getcwd(), os.environ['ATLASNET_OUT'], os.environ.get('ATLASNET_QUICK'))",
    )
    summary = run_sequence(tmp_path / "out", quick=True, progress=False, directory=src)
    assert summary["notebooks"]["00_plot"]["status"] == "ok"
    executed = nbformat.read(tmp_path / "out" / "00_plot.ipynb", as_version=4)
    text = "".join(o.get("text", "") for o in executed.cells[0].outputs)
    assert str(src) in text and str(tmp_path / "out" / "00_plot") in text and text.strip().endswith("1")
    assert list((tmp_path / "out" / "figures").glob("00_plot_00_*.png"))
    record = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert record["notebooks"]["00_plot"]["figures"] >= 1
    cells = record["notebooks"]["00_plot"]["cells"]  # each cell's seconds, for the timings script
    assert len(cells) == 1 and 0 <= cells[0] <= summary["notebooks"]["00_plot"]["seconds"]
    assert 0 < record["seconds"] and record["cpu_count"] == os.cpu_count()


@pytest.mark.slow
def test_run_sequence_kernels_use_local_sockets_and_print_no_tcp_warning(tmp_path, capfd):
    src = tmp_path / "nbs"
    src.mkdir()
    _notebook(
        src / "00_a.ipynb",
        "import json\nfrom ipykernel import get_connection_file\n"
        "print(json.load(open(get_connection_file()))['transport'])",
    )
    _notebook(src / "01_b.ipynb", "print(1 + 1)")
    summary = run_sequence(tmp_path / "out", quick=True, progress=False, directory=src)
    assert [v["status"] for v in summary["notebooks"].values()] == ["ok", "ok"]
    executed = nbformat.read(tmp_path / "out" / "00_a.ipynb", as_version=4)
    assert "".join(o.get("text", "") for o in executed.cells[0].outputs).strip() == "ipc"
    assert "without encryption" not in capfd.readouterr().err


def _sources(tmp_path, cells: dict):
    """A folder of one-cell notebooks: {name: code}."""
    src = tmp_path / "nbs"
    src.mkdir()
    for name, code in cells.items():
        _notebook(src / f"{name}.ipynb", code)
    return src


@pytest.mark.parametrize("jobs", [1, 2])
@pytest.mark.slow
def test_run_sequence_reports_the_failing_notebook_and_keeps_its_traceback(tmp_path, jobs):
    # one job: the failure stops the sequence; two: the notebook beside it still finishes
    src = _sources(tmp_path, {"00_fails": "raise RuntimeError('broken on purpose')", "01_other": "print('fine')"})
    with pytest.raises(SequenceError, match="00_fails.ipynb failed"):
        run_sequence(tmp_path / "out", progress=False, directory=src, jobs=jobs)
    assert "broken on purpose" in (tmp_path / "out" / "00_fails.ipynb").read_text()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())["notebooks"]
    if jobs == 1:
        assert not (tmp_path / "out" / "01_other.ipynb").exists() and "01_other" not in summary
    else:
        assert summary["01_other"]["status"] == "ok"


@pytest.mark.slow
def test_run_sequence_with_two_jobs_runs_notebooks_side_by_side_each_with_its_own_env(tmp_path):
    src = tmp_path / "nbs"
    src.mkdir()
    code = (
        "import os, time\ntime.sleep(3)\n"
        "print(os.environ['ATLASNET_OUT'], os.environ['OMP_NUM_THREADS'], os.environ.get('ATLASNET_QUICK'))"
    )
    for name in ("00_a", "01_b"):
        _notebook(src / f"{name}.ipynb", code)
    started = time.time()
    summary = run_sequence(tmp_path / "out", quick=False, progress=False, directory=src, jobs=2)
    both = sum(v["seconds"] for v in summary["notebooks"].values())
    assert time.time() - started < both  # side by side, not one after the other
    assert summary["jobs"] == 2 and [summary["notebooks"][n]["status"] for n in ("00_a", "01_b")] == ["ok", "ok"]
    threads = str(max(1, (os.cpu_count() or 1) // 2))
    for name in ("00_a", "01_b"):
        text = "".join(
            o.get("text", "") for o in nbformat.read(tmp_path / "out" / f"{name}.ipynb", as_version=4).cells[0].outputs
        ).split()
        assert text == [str(tmp_path / "out" / name), threads, "None"]


@pytest.mark.slow
def test_executed_copies_record_their_time_and_several_jobs_start_the_longest_first(tmp_path):
    from atlasnet_lib.paper.notebook.sequence import schedule

    src = tmp_path / "nbs"
    src.mkdir()
    for name in ("00_a", "01_b", "02_c"):
        _notebook(src / f"{name}.ipynb", "print(1)")
    summary = run_sequence(tmp_path / "out", progress=False, directory=src)
    copy = nbformat.read(tmp_path / "out" / "01_b.ipynb", as_version=4)
    assert copy.metadata["atlasnet"] == {"seconds": summary["notebooks"]["01_b"]["seconds"], "quick": False}
    for name, seconds in (("00_a", 1.0), ("01_b", 30.0), ("02_c", 5.0)):  # as if these runs had been saved
        nb = nbformat.read(src / f"{name}.ipynb", as_version=4)
        nb.metadata["atlasnet"] = {"seconds": seconds, "quick": False}
        nbformat.write(nb, src / f"{name}.ipynb")
    paths = notebook_paths(directory=src)
    assert [p.stem for p in schedule(paths, 2)] == ["01_b", "02_c", "00_a"]
    assert schedule(paths, 1) == paths


def _tiny_record(folder, out, data="humans"):
    """A laptop-checkpoint record whose command trains 3 steps; ``out`` has a space, so it is quoted in the
    command, as shlex.join writes it (a str.split of the command would break it in two)."""
    (folder / "tiny.pt").write_bytes(b"not used in retrain mode")
    command = "python " + shlex.join(
        [
            "-m",
            "atlasnet_lib",
            "train",
            "--preset",
            "laptop",
            "--data",
            data,
            "--seed",
            "0",
            "--out",
            str(out),
            "--quiet",
            "--no-eval",
            "--set",
            "steps=3",
            "--set",
            "n_patches=2",
        ]
    )
    (folder / "tiny.json").write_text(json.dumps({"command": command}))


@pytest.mark.checkout
@pytest.mark.slow
def test_laptop_checkpoint_retrains_from_the_recorded_command(tmp_path, monkeypatch, data_caches):
    import atlasnet_lib.paper.notebook.laptop as laptop
    from atlasnet_lib.api import load

    _tiny_record(tmp_path, tmp_path / "the run")
    monkeypatch.setattr(laptop, "LAPTOP_DIR", tmp_path)
    path = laptop.laptop_checkpoint("tiny", retrain=True)
    assert path == tmp_path / "the run" / "checkpoint.pt"
    model = load(path)
    cfg = model.cfg
    assert cfg.n_patches == 2 and cfg.steps == 3
    assert json.loads((tmp_path / "the run" / "history.json").read_text())[-1]["step"] == 3
    # the committed file is left alone, and a finished run is reused rather than trained again
    assert (tmp_path / "tiny.pt").read_bytes() == b"not used in retrain mode"
    before = path.stat().st_mtime_ns
    assert laptop.laptop_checkpoint("tiny", retrain=True) == path and path.stat().st_mtime_ns == before


@pytest.mark.checkout
@pytest.mark.slow
def test_retrain_checkpoint_runs_the_recorded_recipe_on_other_data_into_another_folder(
    tmp_path, monkeypatch, boxes_and_cans, capsys
):
    import atlasnet_lib.paper.notebook.laptop as laptop
    from atlasnet_lib.api import load

    _tiny_record(tmp_path, tmp_path / "recorded run")
    monkeypatch.setattr(laptop, "LAPTOP_DIR", tmp_path)
    path = laptop.retrain_checkpoint("tiny", data=f"folder:{boxes_and_cans}", out=tmp_path / "on boxes")
    assert path == tmp_path / "on boxes" / "checkpoint.pt" and not (tmp_path / "recorded run").exists()
    assert load(path).cfg.n_patches == 2
    assert shlex.join(["--data", f"folder:{boxes_and_cans}"]) in capsys.readouterr().out  # what it ran, printed


@pytest.mark.checkout
@pytest.mark.slow
def test_retraining_retrains_the_committed_checkpoint_a_command_starts_from(tmp_path, monkeypatch, data_caches, capsys):
    import atlasnet_lib.paper.notebook.laptop as laptop

    _tiny_record(tmp_path, tmp_path / "base run")
    (tmp_path / "tiny.json").rename(tmp_path / "base.json")
    command = "python " + shlex.join(
        [
            "-m",
            "atlasnet_lib",
            "train",
            "--preset",
            "laptop",
            "--data",
            "humans",
            "--seed",
            "0",
            "--out",
            str(tmp_path / "fine run"),
            "--quiet",
            "--no-eval",
            "--set",
            "steps=6",
            "--set",
            "n_patches=2",
            "--init-from",
            str(tmp_path / "base.pt"),
        ]
    )
    (tmp_path / "fine.json").write_text(json.dumps({"command": command}))
    monkeypatch.setattr(laptop, "LAPTOP_DIR", tmp_path)
    assert laptop.retrain_checkpoint("fine") == tmp_path / "fine run" / "checkpoint.pt"
    printed = capsys.readouterr().out
    assert "retraining base:" in printed  # first the checkpoint it starts from ...
    assert f"--init-from '{tmp_path / 'base run' / 'checkpoint.pt'}'" in printed  # ... then from the retrained one


@pytest.mark.checkout
def test_checkpoint_root_is_the_committed_folder_unless_retraining():
    import atlasnet_lib as an
    from atlasnet_lib.paper.notebook import LAPTOP_DIR, checkpoint_root, laptop_record

    assert checkpoint_root("ae_sphere", retrain=False) == LAPTOP_DIR
    model = an.pretrained("ae_sphere", root=checkpoint_root("ae_sphere", retrain=False))
    assert model.cfg.template == "sphere" and not model.training
    assert model.record.training == laptop_record("ae_sphere")
    with pytest.raises(FileNotFoundError, match="no such laptop checkpoint record"):
        checkpoint_root("no_such_network", retrain=False)


def test_checkpoint_root_in_retrain_mode_fills_a_folder_pretrained_reads(tmp_path, monkeypatch):
    import atlasnet_lib as an
    from atlasnet_lib.paper.notebook import laptop

    src = laptop.LAPTOP_DIR / "ae_sphere.pt"
    monkeypatch.setattr(laptop, "repo_root", lambda: tmp_path)
    monkeypatch.setattr(laptop, "retrain_checkpoint", lambda name: src)  # the run itself is tested above
    root = laptop.checkpoint_root("ae_sphere", retrain=True)
    assert root == tmp_path / "runs" / "retrained"
    assert (root / "ae_sphere.pt").read_bytes() == src.read_bytes()
    assert an.pretrained("ae_sphere", root=root).record.training["command"].startswith("python -m atlasnet_lib train")


def test_quick_and_retrain_modes_read_their_environment_variables(monkeypatch):
    from atlasnet_lib.paper.notebook import quick_mode, retrain_mode

    monkeypatch.setenv("ATLASNET_QUICK", "1")
    monkeypatch.setenv("ATLASNET_RETRAIN", "0")
    assert quick_mode() and not retrain_mode()
    monkeypatch.delenv("ATLASNET_QUICK")
    monkeypatch.setenv("ATLASNET_RETRAIN", "1")
    assert not quick_mode() and retrain_mode()


def _summary(machine_class="CPU with native bf16", precision="fp32", **notebooks):
    return {
        "quick": False,
        "jobs": 2,
        "cpu_count": 2,
        "seconds": 330.0,
        "machine_class": machine_class,
        "precision": precision,
        "gemm_gflops_fp32": 321.0,
        "notebooks": {
            name: {"seconds": sum(c for c in cells if c), "cells": cells} for name, cells in notebooks.items()
        },
    }


def test_the_timings_script_names_each_notebooks_slowest_cells():
    from atlasnet_lib.paper.notebook.timings import format_slowest, slowest_cells

    summary = _summary(**{"00_theory": [None, 4.0, 41.5, None, 9.0], "01_auto": [12.0, None, 58.0]})
    assert slowest_cells(summary, 2) == {"00_theory": [(2, 41.5), (4, 9.0)], "01_auto": [(2, 58.0), (0, 12.0)]}
    text = format_slowest(summary, 2)
    assert "00_theory" in text and "2: 42, 4: 9" in text
    assert text.splitlines()[-2] == (
        "main job: 5.5 minutes (2 notebooks at a time); slowest cell: 01_auto cell 2, 58 s"
    )
    assert text.splitlines()[-1] == "machine: CPU with native bf16, networks in fp32, float32 GEMM 321 GFLOP/s"


def test_the_timings_table_replaces_only_what_is_between_the_markers(tmp_path):
    from atlasnet_lib.paper.notebook.timings import update_readme

    readme, kept = tmp_path / "README.md", tmp_path / "timings.json"
    readme.write_text("intro\n<!-- timings: regenerated -->\nold table\n<!-- /timings -->\nafter\n")
    (tmp_path / "other.md").write_text("no markers\n")
    changed = update_readme(_summary(**{"00_theory": [None, 30.0]}), [readme, tmp_path / "other.md"], kept)
    text = readme.read_text()
    assert changed == [kept, readme] and text.startswith("intro\n<!-- timings: regenerated -->\n| notebook |")
    assert "| 00_theory | 0.5 | 30 |" in text and "old table" not in text
    assert "CPU with native bf16, fp32: minutes" in text and "CPU without native bf16: not measured yet" in text
    assert text.endswith("<!-- /timings -->\nafter\n")
    with pytest.raises(ValueError, match="not a quick run"):
        update_readme({**_summary(), "quick": True}, [readme], kept)


def test_a_run_on_another_machine_class_keeps_the_first_classs_column(tmp_path):
    from atlasnet_lib.paper.notebook.timings import update_readme

    readme, kept = tmp_path / "README.md", tmp_path / "timings.json"
    readme.write_text("<!-- timings -->\n<!-- /timings -->\n")
    update_readme(_summary(**{"00_theory": [None, 30.0]}), [readme], kept)
    update_readme(_summary("CPU without native bf16", **{"00_theory": [None, 48.0]}), [readme], kept)
    assert "| 00_theory | 0.5 | 30 | 0.8 | 48 |" in readme.read_text()
    with pytest.raises(ValueError, match="emulated bf16"):  # never quoted
        update_readme(_summary("CPU without native bf16", "bf16", **{"00_theory": [None, 99.0]}), [readme], kept)
