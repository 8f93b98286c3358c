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
from test_training import Blobs, tiny  # noqa: E402


def _script():
    spec = importlib.util.spec_from_file_location("train_checkpoints", REPO / "scripts" / "train_checkpoints.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _report(command: str) -> str:
    return (f'\tCommand being timed: "{command}"\n\tUser time (seconds): 90.00\n\tSystem time (seconds): 30.00\n'
            "\tPercent of CPU this job got: 99%\n\tElapsed (wall clock) time (h:mm:ss or m:ss): 2:05.50\n")


def test_adopt_records_the_command_and_cpu_time_of_the_run_that_ran(tmp_path, monkeypatch):
    script = _script()
    clean = subprocess.run(["git", "status", "--porcelain", "atlasnet_lib"], capture_output=True, text=True, cwd=REPO)
    if clean.returncode != 0 or clean.stdout.strip():
        pytest.skip("needs a git checkout whose library is committed")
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
