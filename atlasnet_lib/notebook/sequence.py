"""Execute the notebook sequence (the project's main job) and collect the executed notebooks and their figures.

    python -m atlasnet_lib notebooks [--out out/notebooks] [--only 01,03] [--quick]
    python -m atlasnet_lib.notebook.sequence NB.ipynb ...   # drop the tqdm progress bars of saved notebooks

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
import sys
import tempfile
import time
from pathlib import Path

from ..data.paths import atomic_write
from .repo import NOTEBOOK_DIR

__all__ = ["notebook_paths", "run_sequence", "strip_progress_bars", "SequenceError"]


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


def run_sequence(out: str | os.PathLike = "out/notebooks", only: list[str] | None = None, quick: bool = False,
                 timeout: int = 1800, progress: bool = True, directory: Path = NOTEBOOK_DIR) -> dict:
    """Execute the notebooks in order; returns (and writes as ``summary.json``) {name: {seconds, figures, ...}}."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError
    from tqdm.auto import tqdm
    from traitlets.config import Config

    out = Path(out).resolve()
    paths = notebook_paths(only, Path(directory))
    summary: dict = {"quick": quick, "notebooks": {}}
    env_before = {k: os.environ.get(k) for k in ("ATLASNET_QUICK", "ATLASNET_OUT")}
    ipc_dir = tempfile.mkdtemp(prefix="atlasnet-kernels-")  # short path: a Unix socket's name has ~100 bytes
    try:
        for path in tqdm(paths, desc="notebooks", disable=not progress):
            name = path.stem
            nb = nbformat.read(path, as_version=4)
            os.environ["ATLASNET_OUT"] = str(out / name)
            if quick:
                os.environ["ATLASNET_QUICK"] = "1"
            else:
                os.environ.pop("ATLASNET_QUICK", None)
            # Kernel sockets over local IPC, not TCP: nothing listens on the network, and ipykernel's warning about
            # unencrypted TCP (printed once per notebook) is not there to alarm a reader of the job's log.
            ipc = {"transport": "ipc", "ip": os.path.join(ipc_dir, f"k{len(summary['notebooks'])}")}
            sockets = Config({"KernelManager": ipc})
            client = NotebookClient(nb, timeout=timeout, kernel_name="python3", config=sockets,
                                    resources={"metadata": {"path": str(path.parent)}})
            started = time.time()
            error = None
            try:
                client.execute()
            except CellExecutionError as exc:
                error = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
            seconds = round(time.time() - started, 1)
            strip_progress_bars(nb)
            atomic_write(out / path.name, lambda tmp: nbformat.write(nb, tmp))
            figures = _figures(nb, name, out / "figures")
            summary["notebooks"][name] = {"seconds": seconds, "figures": len(figures),
                                          "status": "error" if error else "ok"}
            _write_summary(out, summary)
            if error:
                raise SequenceError(f"{path.name} failed after {seconds:.0f} s: {error} "
                                    f"(the executed copy with the traceback: {out / path.name})")
            if progress:
                tqdm.write(f"{path.name}: {seconds / 60:.1f} min, {len(figures)} figures")
    finally:
        shutil.rmtree(ipc_dir, ignore_errors=True)
        for k, v in env_before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return summary


def _write_summary(out: Path, summary: dict) -> None:
    atomic_write(out / "summary.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=2) + "\n"))


if __name__ == "__main__":  # python -m atlasnet_lib.notebook.sequence NB.ipynb ...: strip progress bars in place
    import nbformat

    for arg in sys.argv[1:]:
        notebook = nbformat.read(arg, as_version=4)
        n = strip_progress_bars(notebook)
        atomic_write(Path(arg), lambda tmp: nbformat.write(notebook, tmp))
        print(f"{arg}: {n} progress bars removed")
