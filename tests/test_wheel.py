"""The library from an installed wheel, outside the clone: scripts/check_wheel.sh builds it, installs it in a fresh
venv and runs the public API end to end there (pretrained with root, reconstruct with refine, save, up="auto"),
then a copy of a test file that needs no clone."""

import subprocess
from pathlib import Path

import pytest

pytestmark = [pytest.mark.checkout, pytest.mark.slow]
REPO = Path(__file__).resolve().parents[1]


def test_the_api_runs_end_to_end_from_the_installed_wheel(data_caches):
    proc = subprocess.run(
        ["bash", str(REPO / "scripts" / "check_wheel.sh"), "tests/test_checks.py"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=1200,
    )
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    assert "up='auto'" in proc.stdout + proc.stderr
