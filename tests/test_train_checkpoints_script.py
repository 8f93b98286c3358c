"""scripts/train_checkpoints.py --adopt: a finished run started by hand becomes a checkpoint, recorded as it ran."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from atlasnet_lib.training import train

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))
from helpers import Blobs, tiny  # noqa: E402


def _script():
    spec = importlib.util.spec_from_file_location("train_checkpoints", REPO / "scripts" / "train_checkpoints.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _needs_a_committed_library():
    clean = subprocess.run(["git", "status", "--porcelain", "atlasnet_lib"], capture_output=True, text=True, cwd=REPO)
    if clean.returncode != 0 or clean.stdout.strip():
        pytest.skip("needs a git checkout whose library is committed")


def _report(command: str) -> str:
    return (
        f'\tCommand being timed: "{command}"\n\tUser time (seconds): 90.00\n\tSystem time (seconds): 30.00\n'
        "\tPercent of CPU this job got: 99%\n\tElapsed (wall clock) time (h:mm:ss or m:ss): 2:05.50\n"
    )


def test_adopt_records_the_command_and_cpu_time_of_the_run_that_ran(tmp_path, monkeypatch):
    script = _script()
    _needs_a_committed_library()
    run = tmp_path / "run"
    train(tiny(epochs=2), Blobs(8, 0), Blobs(4, 1), run, progress=False)
    command = f".venv/bin/python -m atlasnet_lib train --preset laptop --data objects --out {run}"
    (tmp_path / "time.log").write_text(_report(command))
    monkeypatch.setattr(script, "OUT", tmp_path / "out")
    (tmp_path / "out").mkdir()
    record = script.adopt("ae_25patches", str(tmp_path / "time.log"), "HEAD")
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=REPO).stdout.strip()
    assert record["command"] == f"python -m atlasnet_lib train --preset laptop --data objects --out {run}"
    assert record["commit"] == head
    assert record["cpu_minutes_this_run"] == 2.0 and record["wall_minutes"] == pytest.approx(2.09, abs=0.01)
    assert record["steps"] == 4 and record["final_test_chamfer"] is not None
    assert json.loads((tmp_path / "out" / "ae_25patches.json").read_text()) == record
    assert (tmp_path / "out" / "ae_25patches.pt").is_file()


def test_adopt_refuses_a_report_that_is_not_a_training_run(tmp_path):
    script = _script()
    (tmp_path / "time.log").write_text(_report("python benchmarks/recipe.py --plot"))
    with pytest.raises(SystemExit, match="not an atlasnet_lib training command"):
        script.adopt("ae_25patches", str(tmp_path / "time.log"), "HEAD")
    (tmp_path / "plain.log").write_text("real 1m2s\n")
    with pytest.raises(SystemExit, match="not a GNU time -v report"):
        script.adopt("ae_25patches", str(tmp_path / "plain.log"), "HEAD")


def test_adopt_refuses_an_unfinished_run(tmp_path):
    script = _script()
    run = tmp_path / "run"
    train(tiny(epochs=3), Blobs(8, 0), None, run, progress=False, stop_after_epochs=1)
    (tmp_path / "time.log").write_text(_report(f"python -m atlasnet_lib train --out {run}"))
    with pytest.raises(SystemExit, match="finish it first"):
        script.adopt("ae_25patches", str(tmp_path / "time.log"), "HEAD")


def test_library_code_ignores_documentation_but_not_code(tmp_path, monkeypatch):
    script = _script()
    git = lambda *a: subprocess.run(["git", *a], cwd=tmp_path, check=True, capture_output=True, text=True).stdout
    git("init", "-q")
    git("config", "user.email", "t@t"), git("config", "user.name", "t")
    lib = tmp_path / "atlasnet_lib"
    lib.mkdir()

    def commit(text):
        (lib / "m.py").write_text(text)
        git("add", "-A"), git("commit", "-qm", "x")
        return git("rev-parse", "HEAD").strip()

    first = commit('"""Module."""\n\ndef f(x):\n    """Twice x."""\n    return 2 * x\n')
    docs = commit('"""Module, documented."""\n\n\ndef f(x):  # why\n    """Two times x."""\n    return 2 * x\n')
    code = commit('"""Module, documented."""\n\n\ndef f(x):\n    return 3 * x\n')
    monkeypatch.setattr(script, "REPO", tmp_path)
    assert script.library_code(first) == script.library_code(docs) != script.library_code(code)


def test_adopt_across_a_code_change_needs_a_run_that_reproduced_the_weights(tmp_path, monkeypatch):
    script = _script()
    _needs_a_committed_library()
    # the library at "OLD" computes otherwise than at HEAD
    monkeypatch.setattr(script, "library_code", lambda commit: {"m.py": "old" if commit == "OLD" else "new"})
    monkeypatch.setattr(script, "OUT", tmp_path / "out")
    (tmp_path / "out").mkdir()
    for name, shapes in (("run", 0), ("again", 0), ("other", 2)):  # "other": the same config on other shapes
        train(tiny(epochs=2), Blobs(8, shapes), Blobs(4, 1), tmp_path / name, progress=False)
    train(tiny(epochs=2, lr=2e-3), Blobs(8, 0), Blobs(4, 1), tmp_path / "changed", progress=False)
    (tmp_path / "time.log").write_text(_report(f"python -m atlasnet_lib train --out {tmp_path / 'run'}"))
    with pytest.raises(SystemExit, match="code differs from OLD"):
        script.adopt("ae_25patches", str(tmp_path / "time.log"), "OLD")
    with pytest.raises(SystemExit, match="another configuration"):
        script.adopt(
            "ae_25patches", str(tmp_path / "time.log"), "OLD", reproduced_by=(str(tmp_path / "changed"), "HEAD")
        )
    with pytest.raises(SystemExit, match="other weights"):
        script.adopt("ae_25patches", str(tmp_path / "time.log"), "OLD", reproduced_by=(str(tmp_path / "other"), "HEAD"))
    with pytest.raises(SystemExit, match="shows nothing about the library now"):
        script.adopt("ae_25patches", str(tmp_path / "time.log"), "OLD", reproduced_by=(str(tmp_path / "again"), "OLD"))
    record = script.adopt(
        "ae_25patches", str(tmp_path / "time.log"), "OLD", reproduced_by=(str(tmp_path / "again"), "HEAD")
    )
    assert record["commit"] == "OLD" and record["cpu_minutes_this_run"] == 2.0
    again_cpu = sum(h["cpu_seconds"] for h in json.loads((tmp_path / "again" / "history.json").read_text())) / 60
    assert record["reproduced_by"] == {
        "run": str(tmp_path / "again"),
        "commit": record["reproduced_by"]["commit"],
        "cpu_minutes_total": round(again_cpu, 2),
        "weights": "identical",
    }
    assert json.loads((tmp_path / "out" / "ae_25patches.json").read_text()) == record
