"""Timing and peak-memory helpers shared by the benchmark scripts."""

from __future__ import annotations

import statistics
import time
from pathlib import Path


def median_seconds(fn, repeats: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _status_kb(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"{field} not in /proc/self/status")


def peak_extra_mb_fresh(setup, run) -> float:
    """:func:`peak_extra_mb` in a fresh spawned process: ``setup()`` builds the inputs there, then the peak of
    ``run(inputs)`` is measured, with no earlier call having grown the heap. Both must be picklable (top level)."""
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(_fresh_child, (setup, run))


def _fresh_child(setup, run) -> float:
    inputs = setup()
    return peak_extra_mb(lambda: run(inputs))


def peak_extra_mb(fn) -> float:
    """Peak resident memory that ``fn()`` adds above what the process holds before it (Linux).

    Writing 5 to /proc/self/clear_refs resets the peak (VmHWM) to the current RSS, so the figure is the true high
    water mark of this call, not of anything earlier in the process.
    """
    Path("/proc/self/clear_refs").write_text("5")
    before = _status_kb("VmRSS")
    fn()
    return (_status_kb("VmHWM") - before) / 1024.0
