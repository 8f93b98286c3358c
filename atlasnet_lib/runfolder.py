"""Run folders: where ``train --out DIR`` may write, and one training process per folder at a time.

A run folder holds what training writes -- ``checkpoint.pt``, ``history.csv``, ``history.json`` -- beside a
marker, ``atlasnet_run.json``, written when the folder is first used, and a lock file, ``atlasnet_run.lock``.

Which folders training may use (so that it never writes over a user's own file):

- a folder that does not exist yet (created), or an empty one;
- a run folder of this project: it has the marker;
- a run folder made before the marker existed: no marker, but ``checkpoint.pt`` loads as this project's checkpoint
  and ``history.json`` as its history (both, since the old loop always wrote the two together). Such a folder is
  adopted: the marker is written into it, with a notice;
- anything else is refused with the list of files that are not this project's.

While training, the folder is locked: an exclusive ``fcntl.flock`` on the lock file, which holds the owner's PID.
The kernel drops the lock when its process dies, however it dies, so a lock that can be taken while the file still
names another PID is stale (that process was killed): it is taken over with a notice. A clean finish empties the
file, so resuming a finished or stopped run prints nothing.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import sys
from contextlib import contextmanager
from pathlib import Path

from .checkpoints import load_checkpoint
from .checks import OutputError
from .files import UNWRITABLE, atomic_write

__all__ = ["RunFolderError", "MARKER", "LOCK_FILE", "RUN_FILES", "check_run_folder", "run_folder"]

MARKER = "atlasnet_run.json"
LOCK_FILE = "atlasnet_run.lock"
RUN_FILES = ("checkpoint.pt", "history.csv", "history.json")
MARKER_CONTENT = {"what": "an atlasnet_lib training run folder", "format_version": 1, "written_by_training": RUN_FILES}
# Temporary files of our atomic writes (a run killed mid-write leaves one behind): ours, not the user's.
OWN_TEMP = re.compile(r"^\.(checkpoint\.pt\..+\.tmp|history\..+\.(csv|json)|atlasnet_run\..+\.json)$")
LIST_AT_MOST = 12


class RunFolderError(ValueError):
    """A folder that training must not use: a file, someone else's files, or a run another process is training."""


def _notice(text: str) -> None:
    print(f"notice: {text}", file=sys.stderr, flush=True)


def _is_marker(path: Path) -> bool:
    try:
        return json.loads(path.read_text()).get("what") == MARKER_CONTENT["what"]
    except (OSError, ValueError, AttributeError):
        return False


def _is_legacy_run(folder: Path) -> bool:
    """checkpoint.pt and history.json as the project's training loop writes them (see the module docstring)."""
    try:
        history = json.loads((folder / "history.json").read_text())
        load_checkpoint(folder / "checkpoint.pt")
    except Exception:  # any file torch cannot read as ours (garbage can raise nearly anything in the unpickler)
        return False
    return isinstance(history, list) and all(isinstance(r, dict) and "epoch" in r for r in history)


def _foreign_files(folder: Path) -> list[str]:
    """Names in ``folder`` that are not this project's; [] for an empty folder or a run folder."""
    names = sorted(os.listdir(folder))
    if MARKER in names and _is_marker(folder / MARKER):
        return []
    ours = {LOCK_FILE} | {n for n in names if OWN_TEMP.match(n)}
    rest = [n for n in names if n not in ours]
    if not rest:
        return []
    if {"checkpoint.pt", "history.json"} <= set(rest) and _is_legacy_run(folder):
        return []
    return rest


def _lock_holder(fd: int) -> int | None:
    text = os.pread(fd, 64, 0).decode(errors="replace").strip()
    return int(text) if text.isdigit() else None


def _busy(folder: Path, pid: int | None) -> RunFolderError:
    who = f"process {pid}" if pid is not None else "another process"
    return RunFolderError(f"{folder} is in use by {who} (a training run holds {folder / LOCK_FILE})")


def check_run_folder(folder: str | os.PathLike) -> None:
    """Raise ``RunFolderError`` unless training may write into ``folder`` now; changes nothing on disk.

    The CLI calls it before the (possibly slow) datasets are opened, so a refusal comes at once."""
    folder = Path(folder)
    if not folder.exists():
        return
    if not folder.is_dir():
        raise RunFolderError(
            f"{folder} is a file, not a folder: give train --out a new or empty folder, or an "
            "earlier run folder of this project"
        )
    lock = folder / LOCK_FILE
    if lock.is_file():
        fd = os.open(lock, os.O_RDONLY | os.O_CLOEXEC)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(fd, fcntl.LOCK_UN)
        except BlockingIOError:
            raise _busy(folder, _lock_holder(fd)) from None
        finally:
            os.close(fd)
    foreign = _foreign_files(folder)
    if foreign:
        listing = ", ".join(foreign[:LIST_AT_MOST]) + (
            f" and {len(foreign) - LIST_AT_MOST} more" if len(foreign) > LIST_AT_MOST else ""
        )
        raise RunFolderError(
            f"{folder} holds files that are not from an atlasnet_lib training run ({listing}); "
            f"training would write {', '.join(RUN_FILES)} there: give --out a new or empty folder "
            f"(or an earlier run folder, marked by {MARKER})"
        )


def _unwritable(folder: Path, exc: OSError):
    """A run folder the file system will not let us create or lock (read-only, full, no permission): one error line
    naming it (``checks.OutputError``); any other OSError as it is."""
    if exc.errno in UNWRITABLE:
        raise OutputError(f"{folder}: cannot write: {os.strerror(exc.errno).lower()}") from None
    raise exc


def _take_lock(folder: Path) -> int:
    fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        pid = _lock_holder(fd)
        os.close(fd)
        raise _busy(folder, pid) from None
    previous = _lock_holder(fd)
    if previous is not None and previous != os.getpid():
        try:
            os.kill(previous, 0)
            why = "its PID was reused: that process does not hold the lock"
        except ProcessLookupError:
            why = "no longer running"
        except PermissionError:
            why = "its PID is now another user's process, which does not hold the lock"
        _notice(f"{folder}: taking over the stale lock of process {previous} ({why})")
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def _release_lock(fd: int) -> None:
    os.ftruncate(fd, 0)  # an empty lock file after a clean finish: the next run has nothing to take over
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)


@contextmanager
def run_folder(folder: str | os.PathLike):
    """Check ``folder`` (see :func:`check_run_folder`), create it if needed, lock it and mark it as a run folder
    for the duration of the ``with`` block; yields the folder as a ``Path``."""
    folder = Path(folder)
    check_run_folder(folder)
    legacy = folder.is_dir() and not (folder / MARKER).exists() and (folder / "checkpoint.pt").exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = _take_lock(folder)
    except OSError as exc:
        _unwritable(folder, exc)
    try:
        if not (folder / MARKER).exists():
            if legacy:
                _notice(
                    f"{folder}: an earlier run of this project (checkpoint.pt and history.json, no {MARKER} "
                    f"yet): marked as a run folder and continued"
                )
            atomic_write(folder / MARKER, lambda tmp: Path(tmp).write_text(json.dumps(MARKER_CONTENT, indent=1)))
        yield folder
    finally:
        _release_lock(fd)
