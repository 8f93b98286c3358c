"""benchmarks/precision.py at tiny sizes: it prints every key its docstring lists, with positive numbers, and on a
CPU without native bf16 it times float32 alone and prints no bf16 figure (unless --force-bf16, labelled)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import load_benchmark

from atlasnet_lib import precision

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "precision.py"
TASKS = ("train_step", "reconstruct", "orientation")
FP32_KEYS = ("gemm_gflops_fp32", *(f"seconds_{t}_fp32" for t in TASKS))
BF16_KEYS = ("gemm_gflops_bf16", *(f"seconds_{t}_bf16" for t in TASKS), *(f"bf16_over_fp32_{t}" for t in TASKS))
pytestmark = pytest.mark.checkout


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("precision")


def _common(result: dict, native: bool) -> None:
    assert result["small"] is True and result["native_bf16"] is native
    assert result["auto_picks"] == ("bf16" if native else "fp32")
    assert isinstance(result["avx512_bf16"], bool) and isinstance(result["amx"], bool)
    assert result["threads"] >= 1 and result["gemm_n"] == 512
    for key in FP32_KEYS:
        assert result[key] > 0, key


@pytest.mark.slow  # a fresh process: imports, the checkpoint and every warm-up again, about 20 s
def test_small_run_prints_every_key():
    proc = subprocess.run(
        [sys.executable, str(BENCH), "--small"], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    native = precision.native_bf16("cpu")
    _common(result, native)
    if native:
        assert result["bf16_emulated"] is False and "bf16_skipped" not in result
        for key in BF16_KEYS:
            assert result[key] > 0, key
        for task in TASKS:
            ratio = result[f"seconds_{task}_bf16"] / result[f"seconds_{task}_fp32"]
            assert result[f"bf16_over_fp32_{task}"] == pytest.approx(ratio, rel=1e-2)
    else:  # this CPU would emulate bf16: the same as the monkeypatched test below, for real
        assert not {k for k in result if "bf16" in k} - {"native_bf16", "avx512_bf16", "bf16_skipped"}


def _printed(capsys) -> dict:
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.parametrize("force", [False, True])
def test_no_bf16_timings_without_native_bf16(bench, capsys, monkeypatch, force):
    """Where bf16 would be emulated only float32 is timed; --force-bf16 times bf16 too, labelled as emulated."""
    monkeypatch.delenv(precision.PRECISION_ENV, raising=False)
    monkeypatch.setattr(precision, "native_bf16", lambda device="cpu": False)
    precision._warn_emulated.cache_clear()
    if force:
        with pytest.warns(UserWarning, match="emulates"):  # reconstruct(precision="bf16") says it will be slow
            result = bench.main(small=True, force_bf16=True)
    else:
        result = bench.main(small=True)
    assert _printed(capsys) == result
    _common(result, native=False)
    if force:
        assert result["bf16_emulated"] is True and "bf16_skipped" not in result
        for key in BF16_KEYS:
            assert result[key] > 0, key
    else:
        assert {k for k in result if "bf16" in k} == {"native_bf16", "avx512_bf16", "bf16_skipped"}
        assert result["bf16_skipped"].startswith("no native bf16 on this CPU: ")
