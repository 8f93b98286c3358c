"""Execute the notebook sequence (the project's main job) and collect the executed notebooks and their figures.

    python -m atlasnet_lib.paper notebooks [--out out/notebooks] [--only 01,03] [--quick]
    python -m atlasnet_lib.paper.notebook.sequence NB.ipynb ...   # drop the tqdm progress bars of saved notebooks

Each notebook runs in a fresh kernel with ``notebooks/`` as its working directory, exactly as a reader's JupyterLab
would run it (default mode: checkpoints loaded, nothing retrained, unless ``ATLASNET_RETRAIN=1``). The executed copy
goes to ``OUT/<name>.ipynb``, every PNG it displayed to ``OUT/figures/<name>_<cell>_<k>.png``, files the notebook
writes itself to ``OUT/<name>/`` (its ``ATLASNET_OUT``), and ``OUT/summary.json`` records the wall time and status of
each. A failing cell stops the run with one error naming the notebook and the cell; the partly executed notebook is
still written, so the traceback can be read in it.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import tempfile
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from datetime import datetime
from pathlib import Path

import torch
from tqdm.auto import tqdm

from ...checkout import NOTEBOOK_DIR
from ...files import atomic_write
from ...precision import native_bf16, resolve

__all__ = [
    "notebook_paths",
    "run_sequence",
    "schedule",
    "strip_progress_bars",
    "cell_seconds",
    "SequenceError",
    "machine",
    "machine_class",
    "gemm_gflops",
]


class SequenceError(RuntimeError):
    """A notebook of the sequence failed."""


def notebook_paths(only: list[str] | None = None, directory: Path = NOTEBOOK_DIR) -> list[Path]:
    """The numbered notebooks (``NN_name.ipynb``) in order; ``only``: prefixes such as ``["01", "03"]``."""
    if not directory.is_dir():
        raise FileNotFoundError(f"{directory}: the notebooks folder is missing (run from a clone of the project)")
    paths = sorted(p for p in directory.glob("[0-9][0-9]_*.ipynb"))
    if only:
        unknown = [o for o in only if not any(p.name.startswith(o) for p in paths)]
        if unknown:
            raise ValueError(f"no notebook matches {unknown}; have {[p.name for p in paths]}")
        paths = [p for p in paths if any(p.name.startswith(o) for o in only)]
    return paths


TQDM_TEXT = re.compile(r"^\s*(\S.*: )?\s*\d+%\|")


def strip_progress_bars(nb) -> int:
    """Drop the tqdm progress-bar widgets from a notebook's outputs; returns how many were dropped.

    A saved notebook keeps only the *first* text rendering of a tqdm.auto bar ("0%| | 0/26"), and nbstripout removes
    the widget state that would redraw it, so on GitHub every finished loop would read as not started. The printed
    results below each loop say what it did.
    """
    dropped = 0
    for cell in nb.cells:
        if cell.get("cell_type") != "code":
            continue
        keep = []
        for output in cell.get("outputs", []):
            data = output.get("data", {})
            if "application/vnd.jupyter.widget-view+json" in data and TQDM_TEXT.match(data.get("text/plain", "")):
                dropped += 1
                continue
            keep.append(output)
        cell["outputs"] = keep
    return dropped


def _figures(nb, name: str, out: Path) -> list[str]:
    written = []
    for c, cell in enumerate(nb.cells):
        k = 0
        for output in cell.get("outputs", []):
            png = output.get("data", {}).get("image/png")
            if png:
                path = out / f"{name}_{c:02d}_{k}.png"
                data = base64.b64decode(png)
                atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))
                written.append(path.name)
                k += 1
    return written


def run_sequence(
    out: str | os.PathLike = "out/notebooks",
    only: list[str] | None = None,
    quick: bool = False,
    timeout: int = 1800,
    progress: bool = True,
    directory: Path = NOTEBOOK_DIR,
    jobs: int = 1,
    threads: int | None = None,
) -> dict:
    """Execute the notebooks; returns (and writes as ``summary.json``) {name: {seconds, figures, ...}}.

    ``jobs`` > 1 runs that many notebooks at once; the notebooks are independent (each loads what it needs from
    checkpoints and caches). Each kernel gets ``threads`` threads: by default the machine's cores divided among the
    jobs, or the kernel's own default with one job. A notebook's own run is one process most of
    the time -- meshing, Poisson, Metro and small-batch networks leave the second core idle -- so two at a time fill
    both cores. The notebooks whose saved copies took longest (``metadata.atlasnet.seconds``) start first;
    the first failure stops new notebooks from starting and is raised when the running ones have finished.
    """
    if jobs < 1:
        raise ValueError(f"run_sequence: jobs must be >= 1, got {jobs}")
    out = Path(out).resolve()
    paths = notebook_paths(only, Path(directory))
    paths = schedule(paths, jobs)
    summary: dict = {
        "quick": quick,
        "jobs": jobs,
        "cpu_count": os.cpu_count(),
        **machine(),
        "seconds": None,
        "notebooks": {},
    }
    started = time.time()
    if threads is None and jobs > 1:
        threads = max(1, (os.cpu_count() or 1) // jobs)
    ipc_dir = tempfile.mkdtemp(prefix="atlasnet-kernels-")  # short path: a Unix socket's name has ~100 bytes
    bar = tqdm(total=len(paths), desc="notebooks", disable=not progress)
    failure = None
    try:
        with ThreadPoolExecutor(jobs) as pool:
            queue = list(enumerate(paths))
            running: dict = {}
            while queue or running:
                while queue and len(running) < jobs and failure is None:
                    k, path = queue.pop(0)
                    env = _kernel_env(out / path.stem, quick, threads)
                    running[pool.submit(_execute, path, out, env, os.path.join(ipc_dir, f"k{k}"), timeout)] = path
                if not running:
                    break
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    path = running.pop(future)
                    seconds, figures, error, cells = future.result()
                    summary["notebooks"][path.stem] = {
                        "seconds": seconds,
                        "figures": figures,
                        "status": "error" if error else "ok",
                        "cells": cells,
                    }
                    summary["seconds"] = round(time.time() - started, 1)
                    _write_summary(out, summary)
                    bar.update()
                    if error and failure is None:
                        failure = SequenceError(
                            f"{path.name} failed after {seconds:.0f} s: {error} "
                            f"(the executed copy with the traceback: {out / path.name})"
                        )
                    elif progress and not error:
                        tqdm.write(f"{path.name}: {seconds / 60:.1f} min, {figures} figures")
    finally:
        bar.close()
        shutil.rmtree(ipc_dir, ignore_errors=True)
    if failure is not None:
        raise failure
    return summary


def machine() -> dict:
    """What the run's figures depend on: the precision the kernels' networks run at (they inherit this process's
    environment), the machine's class (native bf16 or not) and its float32 GEMM rate, measured now."""
    return {
        "precision": resolve(),
        "machine_class": machine_class(),
        "gemm_gflops_fp32": round(gemm_gflops(torch.float32), 1),
    }


def machine_class() -> str:
    return "CPU with native bf16" if native_bf16() else "CPU without native bf16"


def gemm_gflops(dtype, n: int = 2048, repeats: int = 5) -> float:
    """The rate of an n x n matrix product in ``dtype`` with torch's threads, in GFLOP/s (the best of ``repeats``)."""
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    torch.mm(a, b)  # warm-up
    best = min(_timed(torch.mm, a, b) for _ in range(repeats))
    return 2 * n**3 / best / 1e9


def _timed(f, *args) -> float:
    started = time.perf_counter()
    f(*args)
    return time.perf_counter() - started


def schedule(paths: list[Path], jobs: int) -> list[Path]:
    """The order notebooks start in: as given for one job; longest recorded run first for several, so that the
    long ones do not start last and leave a core idle at the end."""
    return list(paths) if jobs <= 1 else sorted(paths, key=lambda p: -_recorded_seconds(p))


def _recorded_seconds(path: Path) -> float:
    """How long the saved copy of a notebook took when this runner executed it (``metadata.atlasnet.seconds``,
    which :func:`_execute` writes into every executed copy; 0 when absent)."""
    try:
        return float(json.loads(Path(path).read_text())["metadata"]["atlasnet"]["seconds"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0.0


def _kernel_env(notebook_out: Path, quick: bool, threads: int | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "ATLASNET_QUICK"}
    env["ATLASNET_OUT"] = str(notebook_out)
    if quick:
        env["ATLASNET_QUICK"] = "1"
    if threads is not None:
        for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env[name] = str(threads)
    return env


def _execute(path: Path, out: Path, env: dict, ipc: str, timeout: int) -> tuple[float, int, str | None, list]:
    """Run one notebook in a fresh kernel; write the executed copy and its figures; (seconds, figures, error,
    each code cell's seconds)."""
    # imported here, not at the top: the notebook runner's own dependencies: loaded by the main job only
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError
    from traitlets.config import Config

    nb = nbformat.read(path, as_version=4)
    # Kernel sockets over local IPC, not TCP: nothing listens on the network, and ipykernel's warning about
    # unencrypted TCP (printed once per notebook) is not there to alarm a reader of the job's log.
    sockets = Config({"KernelManager": {"transport": "ipc", "ip": ipc}})
    client = NotebookClient(
        nb, timeout=timeout, kernel_name="python3", config=sockets, resources={"metadata": {"path": str(path.parent)}}
    )
    started = time.time()
    error = None
    try:
        client.execute(env=env)
    except CellExecutionError as exc:
        error = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
    seconds = round(time.time() - started, 1)
    strip_progress_bars(nb)
    # the schedule of the next run with jobs > 1 (longest first) reads this from the saved copy
    nb.metadata["atlasnet"] = {"seconds": seconds, "quick": env.get("ATLASNET_QUICK") == "1"}
    atomic_write(out / path.name, lambda tmp: nbformat.write(nb, tmp))
    return seconds, len(_figures(nb, path.stem, out / "figures")), error, cell_seconds(nb)


def cell_seconds(nb) -> list[float | None]:
    """Each cell's execution time (None for markdown and cells not run), from the timestamps nbclient records in
    ``metadata.execution``."""
    times = []
    for cell in nb.cells:
        stamps = cell.get("metadata", {}).get("execution", {})
        start, end = stamps.get("iopub.execute_input"), stamps.get("shell.execute_reply")
        if cell.get("cell_type") != "code" or not (start and end):
            times.append(None)
            continue
        parse = [datetime.fromisoformat(t.replace("Z", "+00:00")) for t in (start, end)]
        times.append(round((parse[1] - parse[0]).total_seconds(), 1))
    return times


def _write_summary(out: Path, summary: dict) -> None:
    atomic_write(out / "summary.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=2) + "\n"))


if __name__ == "__main__":  # python -m atlasnet_lib.paper.notebook.sequence NB.ipynb ...: strip progress bars in place
    import argparse

    import nbformat

    parser = argparse.ArgumentParser(
        prog="python -m atlasnet_lib.paper.notebook.sequence",
        description="drop the saved tqdm progress bars of executed notebooks, in place",
    )
    parser.add_argument("notebooks", nargs="+", metavar="NB.ipynb")
    for arg in parser.parse_args().notebooks:
        if not Path(arg).is_file():
            parser.error(f"{arg}: no such notebook")
        notebook = nbformat.read(arg, as_version=4)
        n = strip_progress_bars(notebook)
        atomic_write(Path(arg), lambda tmp: nbformat.write(notebook, tmp))
        print(f"{arg}: {n} progress bars removed")
