"""Files on disk: every output the project writes goes through here.

- :func:`atomic_write`: a temp file in the same folder, then a rename, so a crash never leaves a half-written file,
  and a folder that cannot take the file (full disk, read-only, no permission) is one ``OutputError`` naming it.
- :func:`check_destination`: whether a path may be written -- a file of a format that holds the output, never a
  folder, never the input or the checkpoint, never an existing file unless asked.
- :data:`MESH_FORMATS` / :data:`POINT_FORMATS` and :func:`check_output_format`: what a mesh or points are written as.
"""

from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path

from .checks import InputError, OutputError

__all__ = ["atomic_write", "check_destination", "check_output_format", "MESH_FORMATS", "POINT_FORMATS"]


# trimesh writes these; .gltf is left out because it is several files (use .glb), .xyz and .npy hold points only.
MESH_FORMATS = (".glb", ".obj", ".off", ".ply", ".stl")
POINT_FORMATS = (".npy", ".obj", ".ply", ".xyz")


def check_output_format(path: str | os.PathLike, mesh: bool = True) -> None:
    """Raise ``InputError`` naming the accepted extensions unless ``path``'s suffix (any case) can hold the output.

    ``mesh``: True for a mesh (:data:`MESH_FORMATS`, or a point format: its vertices are written, without faces),
    False for points (:data:`POINT_FORMATS`)."""
    suffix = Path(path).suffix.lower()
    accepted = sorted(set(MESH_FORMATS) | set(POINT_FORMATS)) if mesh else list(POINT_FORMATS)
    if suffix not in accepted:
        what = "a mesh" if mesh else "a point cloud (points, no faces)"
        raise InputError(
            f"{path}: cannot write {what} as {suffix or 'a file without extension'}; accepted: {', '.join(accepted)}"
        )


def check_destination(path: str | os.PathLike, protected=(), overwrite: bool = False, mesh: bool | None = True) -> Path:
    """``path`` as a ``Path`` when an output may be written there; else the error that says why.

    Args:
        path: the output file: a file name, never a folder.
        protected: files never written over (the input, the checkpoint), also when ``path`` reaches one through a
            link or under another name.
        overwrite: whether an existing file may be replaced.
        mesh: what is written, for the format check of :func:`check_output_format`: a mesh (True), points (False),
            or anything (None: the suffix is not checked).

    Raises:
        InputError: ``path`` is a folder, is one of ``protected``, or has a suffix that cannot hold the output.
        FileExistsError: ``path`` exists and ``overwrite`` is False.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path} is a folder: give a file name, e.g. {path / 'reconstruction.ply'}")
    for other in protected:
        if path.exists() and Path(other).exists() and os.path.samefile(path, other):
            raise InputError(
                f"{path} is the input or checkpoint file {other}: refusing to write over it "
                "(choose another output name)"
            )
    if path.exists() and not overwrite:
        raise FileExistsError(
            f"{path} already exists: pass overwrite=True (--overwrite) to replace it, or choose another name"
        )
    if mesh is not None:
        check_output_format(path, mesh=mesh)
    return path


def atomic_write(path: str | os.PathLike, write, overwrite: bool = True, temp_suffix: str | None = None) -> Path:
    """Call ``write(tmp_path)`` then rename onto ``path``, so a crash never leaves a half-written file.

    Args:
        path: the file to write; missing parent folders are created.
        write: ``write(tmp_path)`` writes the whole file at ``tmp_path`` (a ``str``, in ``path``'s folder).
        overwrite: replace an existing ``path``. False raises ``FileExistsError`` if ``path`` exists when the file
            is put in place (by a hard link, which unlike a rename refuses to replace: no window between the check
            and the write).
        temp_suffix: the temporary file is ``.{stem}.XXXX{suffix}`` by default, keeping the real suffix because
            numpy/PIL pick the format from it; with ``temp_suffix`` it is ``.{name}.XXXX{temp_suffix}`` instead
            (checkpoints: ``.tmp``, which a resumed run recognises as its own).

    Returns:
        ``path`` as a ``Path``. The file has the mode a plain ``open()`` would give it: the replaced file's, else
        0666 less the umask.

    A folder that cannot take the file -- no space left, a read-only file system, no permission, a quota, a file
    where a folder should be -- raises ``checks.OutputError`` naming ``path`` and the cause, after removing the
    temporary file: nothing is left behind. Any other error of ``write`` propagates, the temporary file removed.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as exc:  # some ancestor of path is a file
        blocker = next((p for p in reversed(path.parents) if p.exists() and not p.is_dir()), path.parent)
        raise OutputError(f"{path}: cannot write: {blocker} is a file, not a folder") from exc
    except OSError as exc:
        if exc.errno in UNWRITABLE:
            raise _output_error(path, exc) from exc
        raise
    prefix, suffix = (f".{path.name}.", temp_suffix) if temp_suffix else (f".{path.stem}.", "".join(path.suffixes[-1:]))
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=prefix, suffix=suffix)
    except OSError as exc:
        if exc.errno in UNWRITABLE:
            raise _output_error(path, exc) from exc
        raise
    os.close(fd)
    try:
        write(tmp)
        # mkstemp makes the file 0600; give it what a plain open() would: the existing file's mode, else 0666 & ~umask
        os.chmod(tmp, _existing_mode(path))
        if overwrite:
            os.replace(tmp, path)
        else:
            _place_new(tmp, path)
    except BaseException as exc:
        cause = _unwritable_cause(exc, path, tmp)  # before the unlink, which frees the space a full disk lacked
        if os.path.exists(tmp):
            os.unlink(tmp)
        if cause is not None:
            raise _output_error(path, cause) from exc
        raise
    return path


# What a folder can answer a write with that the user fixes by writing elsewhere (or freeing space): reported as
# checks.OutputError. Other OSErrors (an I/O error, a bug passing a bad name) keep their type and traceback.
UNWRITABLE = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG}


def _output_error(path: Path, exc: OSError) -> OutputError:
    return OutputError(f"{path}: cannot write: {os.strerror(exc.errno).lower()}")


def _unwritable_cause(exc: BaseException, path: Path, tmp: str) -> OSError | None:
    """The ``UNWRITABLE`` OSError about the output behind ``exc``: ``exc`` itself, or one it was raised while
    handling -- torch.save answers a full disk with ``RuntimeError: [enforce fail at inline_container.cc]`` raised
    while closing its zip writer after the ``OSError``."""
    if not isinstance(exc, Exception):  # an interrupt stays an interrupt
        return None
    seen, short_write = set(), False
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in UNWRITABLE and _names_output(exc, path, tmp):
            return exc
        short_write |= isinstance(exc, OSError) and exc.errno is None
        exc = exc.__cause__ or exc.__context__
    # numpy's tofile reports a full disk as "OSError: 300000 requested and 16352 written", without errno
    if short_write and _free_bytes(path.parent) < FULL_BELOW:
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return None


FULL_BELOW = 1 << 20  # bytes: a failed write into a folder with less free space than this met a full disk


def _free_bytes(folder: Path) -> float:
    try:
        st = os.statvfs(folder)
    except (AttributeError, OSError):  # no statvfs (Windows): cannot tell
        return float("inf")
    # root may fill the blocks reserved for it, others only the available ones
    return (st.f_bfree if os.name == "posix" and os.geteuid() == 0 else st.f_bavail) * st.f_frsize


def _names_output(exc: OSError, path: Path, tmp: str) -> bool:
    """Whether ``exc`` is about the output (no file name: a failed write to the open temp file; or the temp file,
    the output, their folder) rather than some other file ``write`` touched, e.g. a source it read."""
    if exc.filename is None:
        return True
    ours = {os.path.abspath(p) for p in (tmp, path, path.parent)}
    return os.path.abspath(os.fsdecode(exc.filename)) in ours


def _existing_mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _place_new(tmp: str, path: Path) -> None:
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise FileExistsError(f"{path} already exists") from None
    except OSError:  # a file system without hard links: check, then rename
        if path.exists():
            raise FileExistsError(f"{path} already exists") from None
        os.replace(tmp, path)
        return
    os.unlink(tmp)
