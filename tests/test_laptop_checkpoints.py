"""The committed laptop checkpoints: small, documented, and re-evaluating to the numbers recorded beside them."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from atlasnet_lib.paper.notebook import LAPTOP_DIR
from atlasnet_lib.paper.reproduce import FAUST_CHECKPOINTS, TABLE1_CHECKPOINTS

pytestmark = pytest.mark.checkout

REPO = Path(__file__).resolve().parents[1]
EXPECTED = sorted({*TABLE1_CHECKPOINTS.values(), *FAUST_CHECKPOINTS.values(), "svr_25patches", "svr_points"})
PRESENT = sorted(p.stem for p in LAPTOP_DIR.glob("*.pt"))


def test_checkpoints_are_small_and_documented():
    total = 0.0
    for name in PRESENT:
        pt = LAPTOP_DIR / f"{name}.pt"
        record = json.loads((LAPTOP_DIR / f"{name}.json").read_text())
        size = pt.stat().st_size / 2**20
        total += size
        assert size <= 8.0, f"{name}: {size:.1f} MB"
        assert record["command"].startswith("python -m atlasnet_lib train") and record["seed"] == 0
        assert 0 < record["cpu_minutes_total"] <= 30, f"{name}: {record['cpu_minutes_total']} CPU-minutes"
        assert record["commit"] and "uncommitted" not in record["commit"], f"{name}: trained from {record['commit']}"
        # both measured the same way (regular grid, unaugmented shapes), so the train/test gap is readable
        assert record["final_test_chamfer"] is not None and record["final_train_chamfer"] is not None
        assert record["steps"] > 0
    assert total <= 60.0


# Each checkpoint re-evaluating to its recorded test Chamfer, on the data and categories it records, goes through the
# public API: tests/test_api.py (test_every_shipped_network_...).


@pytest.mark.skipif(
    set(EXPECTED) - set(PRESENT),
    reason=f"laptop checkpoints not all trained yet: {sorted(set(EXPECTED) - set(PRESENT))}",
)
@pytest.mark.slow
def test_reproduce_command_prints_tables_and_claims(data_caches):
    proc = subprocess.run(
        [sys.executable, "-m", "atlasnet_lib.paper", "reproduce", "--quick", "--quiet"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout.strip().splitlines()
    result = json.loads(out[-1])
    # Table 1's four claims, the refinement's, the FAUST table's
    assert len(result["claims"]) == 6 and all(isinstance(v, bool) for v in result["claims"].values())
    assert "Ours - 25 patches" in result["table1"] and "1 Ref. Human" in result["faust"]
    assert {
        "Ours - 25 patches, held-out pts",
        "Ours - 25 patches + refinement (latent)",
        "Ours - 25 patches + refinement (+ decoder)",
    } <= set(result["table1"])
    assert result["table1"]["Ours - 25 patches + refinement (+ decoder)"]["seconds"] > 0
    assert any(line.startswith("Ours - 25 patches") for line in out)
    for row in result["table1"].values():
        assert row["metro_mean"] is None or row["metro_mean"] > 0
