"""What the machine answers -- a full disk, a read-only folder, a file that is not a checkpoint, a request larger
than the memory, a mesh file without faces -- comes back as one error naming the file and the cause (one line
``error: ...`` and exit code 2 on the command line), and nothing half-written is left behind."""

import errno
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from atlasnet_lib import checks, templates
from atlasnet_lib.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
from atlasnet_lib.checks import InputError, OutputError
from atlasnet_lib.cli import main
from atlasnet_lib.config import preset
from atlasnet_lib.data import load_mesh
from atlasnet_lib.files import atomic_write
from atlasnet_lib.meshing import save_mesh
from atlasnet_lib.models import build_model
from atlasnet_lib.parameterization import save_textured_glb
from atlasnet_lib.templates import grid_bytes, template_grid

REPO = Path(__file__).resolve().parents[1]
CAUSES = {
    errno.ENOSPC: "no space left on device",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EDQUOT: "disk quota exceeded",
}
GIB = 2**30


def files_in(folder: Path) -> list[str]:
    """Every name in ``folder``, temp files (dot names) included."""
    return sorted(p.name for p in folder.iterdir())


def disk_error(code: int, filename=None) -> OSError:
    return OSError(code, os.strerror(code), *([filename] if filename else []))


def half_then(error: OSError):
    """A write callback that writes half a file, then meets ``error``."""

    def write(tmp, *args, **kw):
        Path(tmp).write_bytes(b"ply\nformat ascii 1.0\n")
        raise error

    return write


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    """An untrained two-patch network saved as a checkpoint: enough for the command line to read and run."""
    cfg = preset(
        "laptop",
        n_patches=2,
        n_points=100,
        n_input_points=200,
        latent_dim=16,
        decoder_widths=(16, 16),
        encoder_widths=(16, 16),
        seed=0,
    )
    torch.manual_seed(0)
    model = build_model(cfg)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    save_checkpoint(path, {"model": model.state_dict(), "config": cfg.to_dict()})
    return path


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    path = tmp_path_factory.mktemp("input") / "box.obj"
    trimesh.creation.box((1.0, 0.8, 0.6)).export(path)
    return path


def run_cli(capsys, *argv) -> tuple[int, list[str]]:
    capsys.readouterr()
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err.strip().splitlines()


# -- 1. outputs on a full disk, a read-only file system, without permission, over quota --------------------------


@pytest.mark.parametrize("code", sorted(CAUSES))
def test_atomic_write_failing_mid_write_raises_output_error_naming_path_and_cause_and_leaves_no_temp(tmp_path, code):
    out = tmp_path / "out" / "x.ply"
    with pytest.raises(OutputError) as info:
        atomic_write(out, half_then(disk_error(code)))
    assert str(info.value) == f"{out}: cannot write: {CAUSES[code]}"
    assert isinstance(info.value, InputError) and isinstance(info.value.__cause__, OSError)
    assert files_in(out.parent) == []


def test_atomic_write_on_a_full_disk_keeps_the_previous_file_whole(tmp_path):
    out = tmp_path / "x.txt"
    out.write_text("the previous result")
    with pytest.raises(OutputError, match="no space left on device"):
        atomic_write(out, half_then(disk_error(errno.ENOSPC)))
    assert out.read_text() == "the previous result" and files_in(tmp_path) == ["x.txt"]


def test_atomic_write_into_a_read_only_folder_names_the_output_when_no_temp_file_can_be_made(tmp_path, monkeypatch):
    def read_only(*args, **kw):
        raise disk_error(errno.EROFS, os.path.join(kw.get("dir", ""), ".x.123.ply"))

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    with pytest.raises(OutputError) as info:
        atomic_write(tmp_path / "x.ply", lambda tmp: Path(tmp).write_text("never"))
    assert str(info.value) == f"{tmp_path / 'x.ply'}: cannot write: read-only file system"
    assert files_in(tmp_path) == []


def test_atomic_write_into_a_new_subfolder_of_a_read_only_folder_names_the_output(tmp_path, monkeypatch):
    def read_only(path, *args, **kw):
        raise disk_error(errno.EROFS, path)

    monkeypatch.setattr(os, "mkdir", read_only)
    out = tmp_path / "sub" / "deeper" / "x.ply"
    with pytest.raises(OutputError, match=f"^{out}: cannot write: read-only file system$"):
        atomic_write(out, lambda tmp: Path(tmp).write_text("never"))
    assert files_in(tmp_path) == []


def test_atomic_write_under_a_file_posing_as_a_folder_names_that_file(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    out = tmp_path / "notes.txt" / "x.ply"
    with pytest.raises(OutputError, match=f"{out}: cannot write: {tmp_path / 'notes.txt'} is a file, not a folder"):
        atomic_write(out, lambda tmp: Path(tmp).write_text("never"))
    assert (tmp_path / "notes.txt").read_text() == "mine"


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes into a chmod read-only folder")
def test_atomic_write_into_a_real_read_only_folder_says_permission_denied(tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(OutputError, match=f"^{folder / 'x.ply'}: cannot write: permission denied$"):
            atomic_write(folder / "x.ply", lambda tmp: Path(tmp).write_text("never"))
        assert files_in(folder) == []
    finally:
        folder.chmod(0o755)


def test_a_full_disk_behind_torch_saves_runtime_error_is_still_named(tmp_path):
    """torch.save closes its zip writer after the OSError and raises RuntimeError("[enforce fail ...]") instead."""

    def torch_like(tmp):
        try:
            raise disk_error(errno.ENOSPC)
        except OSError:
            raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 768 vs 662")  # noqa: B904 as torch does

    with pytest.raises(OutputError, match="checkpoint.pt: cannot write: no space left on device"):
        atomic_write(tmp_path / "checkpoint.pt", torch_like)
    assert files_in(tmp_path) == []


def test_atomic_write_keeps_other_os_errors_as_they_are(tmp_path):
    source = tmp_path / "source.bin"  # a file the writer reads, not the output: its errors are not the folder's
    with pytest.raises(PermissionError):
        atomic_write(tmp_path / "x.bin", half_then(disk_error(errno.EACCES, str(source))))
    with pytest.raises(OSError) as info:
        atomic_write(tmp_path / "x.bin", half_then(disk_error(errno.EIO)))
    assert not isinstance(info.value, InputError) and files_in(tmp_path) == []
    (tmp_path / "x.bin").write_text("mine")
    with pytest.raises(FileExistsError):  # overwrite=False keeps its own error
        atomic_write(tmp_path / "x.bin", lambda tmp: Path(tmp).write_text("new"), overwrite=False)
    assert files_in(tmp_path) == ["x.bin"]


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT])
def test_save_checkpoint_failing_at_fsync_keeps_the_previous_checkpoint_and_no_temp(tmp_path, monkeypatch, code):
    """A network file system or a quota often reports the full disk only when the data is flushed."""
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, {"model": {"w": torch.ones(3)}, "config": {}})

    def full_at_flush(fd):
        raise disk_error(code)

    monkeypatch.setattr(os, "fsync", full_at_flush)
    with pytest.raises(OutputError) as info:
        save_checkpoint(path, {"model": {"w": torch.zeros(3)}, "config": {}})
    assert str(info.value) == f"{path}: cannot write: {CAUSES[code]}"
    assert files_in(tmp_path) == ["checkpoint.pt"]
    assert torch.equal(load_checkpoint(path)["model"]["w"], torch.ones(3))


def test_save_checkpoint_still_writes_a_dot_tmp_temp_file_and_fsyncs_it(tmp_path, monkeypatch):
    """The temp name is what a resumed run recognises as its own (training.py, runfolder.OWN_TEMP)."""
    seen = []
    real_fsync = os.fsync

    def spy(fd):
        seen.append(files_in(tmp_path))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", spy)
    save_checkpoint(tmp_path / "checkpoint.pt", {"model": {}, "config": {}})
    assert len(seen) == 1 and len(seen[0]) == 1
    assert seen[0][0].startswith(".checkpoint.pt.") and seen[0][0].endswith(".tmp")
    assert files_in(tmp_path) == ["checkpoint.pt"]


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS])
def test_save_mesh_and_save_textured_glb_name_the_output_and_the_cause(tmp_path, monkeypatch, code):
    V, F = np.eye(3), np.array([[0, 1, 2]])
    fail = half_then(disk_error(code))
    monkeypatch.setattr(trimesh.Trimesh, "export", lambda self, file_obj=None, **kw: fail(file_obj))
    for path, write in [
        (tmp_path / "x.ply", lambda p: save_mesh(p, V, F)),
        (tmp_path / "x.glb", lambda p: save_textured_glb(p, V, F, np.eye(3)[:, :2], np.zeros((4, 4, 3), np.uint8))),
    ]:
        with pytest.raises(OutputError, match=f"^{path}: cannot write: {CAUSES[code]}$"):
            write(path)
    assert files_in(tmp_path) == []


def test_cli_reconstruct_into_a_read_only_folder_is_one_error_line_and_writes_nothing(
    capsys, tiny_ckpt, box, tmp_path, monkeypatch
):
    def read_only(*args, **kw):
        raise disk_error(errno.EROFS)

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    out = tmp_path / "readonly" / "x.ply"
    code, err = run_cli(capsys, "reconstruct", "--checkpoint", tiny_ckpt, "--input", box, "--out", out, "--points", 400)
    assert code == 2 and err == [f"error: {out}: cannot write: read-only file system"]
    assert files_in(tmp_path) == ["readonly"] and files_in(out.parent) == []


def test_cli_reconstruct_on_a_disk_filling_mid_export_leaves_no_half_file(
    capsys, tiny_ckpt, box, tmp_path, monkeypatch
):
    fail = half_then(disk_error(errno.ENOSPC))
    monkeypatch.setattr(trimesh.Trimesh, "export", lambda self, file_obj=None, **kw: fail(file_obj))
    out = tmp_path / "x.ply"
    code, err = run_cli(capsys, "reconstruct", "--checkpoint", tiny_ckpt, "--input", box, "--out", out, "--points", 400)
    assert code == 2 and err == [f"error: {out}: cannot write: no space left on device"]
    assert files_in(tmp_path) == []


def _private_mounts_work() -> bool:
    if os.name != "posix" or os.geteuid() != 0 or not shutil.which("unshare"):
        return False
    probe = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"], capture_output=True)
    return probe.returncode == 0


REAL_DISKS = """
import sys, torch
from atlasnet_lib.checkpoints import save_checkpoint
from atlasnet_lib.checks import OutputError
from atlasnet_lib.meshing import save_mesh
import numpy as np
full, ro = sys.argv[1:]
for write in (lambda: save_checkpoint(full + "/checkpoint.pt", {"model": {"w": torch.zeros(100_000)}, "config": {}}),
              lambda: save_mesh(full + "/x.npy", np.zeros((100_000, 3)), None),
              lambda: save_mesh(ro + "/x.ply", np.eye(3), np.array([[0, 1, 2]])),
              lambda: save_checkpoint(ro + "/run/checkpoint.pt", {"model": {}, "config": {}})):
    try:
        write()
    except OutputError as exc:
        print(exc)
import os
print(sorted(os.listdir(full)), sorted(os.listdir(ro)))
"""


@pytest.mark.skipif(not _private_mounts_work(), reason="needs root and unshare to mount a small tmpfs privately")
def test_real_full_and_read_only_file_systems_give_output_errors_and_leave_nothing(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "ro").mkdir()
    full, ro = tmp_path / "full", tmp_path / "ro"
    script = (
        f"mount -t tmpfs -o size=64k tmpfs {full} && mount -t tmpfs -o ro,size=64k tmpfs {ro} && "
        f"{sys.executable} -c '{REAL_DISKS}' {full} {ro}"
    )
    run = subprocess.run(
        ["unshare", "-m", "sh", "-c", script],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.splitlines() == [
        f"{full}/checkpoint.pt: cannot write: no space left on device",
        f"{full}/x.npy: cannot write: no space left on device",
        f"{ro}/x.ply: cannot write: read-only file system",
        f"{ro}/run/checkpoint.pt: cannot write: read-only file system",
        "[] []",
    ]


# -- 2. a file given as --checkpoint that is not one ----------------------------------------------------------


def _not_checkpoints(folder: Path) -> dict[str, str]:
    """{file name: words its error must hold}."""
    (folder / "notes.txt").write_text("lr 1e-3 worked best\nepochs 120\n")
    junk = bytearray(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    junk[0] = 0x01  # not a zip, not a pickle
    (folder / "random.bin").write_bytes(bytes(junk))
    junk[0] = 0x80  # looks like a pickle's protocol opcode: the unpickler itself meets the garbage
    (folder / "pickle_like.pt").write_bytes(bytes(junk))
    with zipfile.ZipFile(folder / "photos.zip", "w") as z:
        z.writestr("holiday/readme.txt", "not weights")
    np.save(folder / "array.npy", np.zeros((10, 3)))
    (folder / "config.json").write_text('{"n_patches": 25}')
    return {
        "notes.txt": "a text file, starting 'lr 1e-3 worked best'",
        "random.bin": "binary data starting 01",
        "pickle_like.pt": "pickle data without torch.save's magic number",
        "photos.zip": "a zip archive without PyTorch's data.pkl",
        "array.npy": "a NumPy .npy array",
        "config.json": "a JSON file",
    }


def test_load_checkpoint_names_files_that_are_not_pytorch_checkpoints(tmp_path):
    for name, words in _not_checkpoints(tmp_path).items():
        with pytest.raises(CheckpointError) as info:
            load_checkpoint(tmp_path / name)
        message = str(info.value)
        assert message.startswith(f"{tmp_path / name}: not a PyTorch checkpoint file (") and words in message, message
        assert "\n" not in message


@pytest.mark.parametrize(
    "raised, kind",
    [
        (KeyError(101), "KeyError"),
        (IndexError("pop from empty"), "IndexError"),
        (TypeError("bad"), "TypeError"),
        (struct.error("unpack requires a buffer of 4 bytes"), "struct.error"),
    ],
)
def test_load_checkpoint_turns_whatever_the_unpickler_raises_into_a_checkpoint_error(
    tmp_path, monkeypatch, raised, kind
):
    path = tmp_path / "model.pt"
    save_checkpoint(path, {"model": {}, "config": {}})  # passes the format sniffing; the unpickler then fails

    def unpickler_fails(*args, **kw):
        raise raised

    monkeypatch.setattr(torch, "load", unpickler_fails)
    with pytest.raises(CheckpointError, match=f"^{path}: not a PyTorch checkpoint file \\(torch.load: {kind}: "):
        load_checkpoint(path)


def test_cli_evaluate_and_reconstruct_with_a_text_file_as_checkpoint_print_one_error_line(
    capsys, box, tmp_path, monkeypatch
):
    _not_checkpoints(tmp_path)
    monkeypatch.chdir(tmp_path)
    code, err = run_cli(capsys, "evaluate", "--checkpoint", "notes.txt")
    assert code == 2 and err == [
        "error: notes.txt: not a PyTorch checkpoint file (a text file, starting 'lr 1e-3 worked best')"
    ]
    for name in ("random.bin", "photos.zip", "array.npy", "config.json", "pickle_like.pt"):
        code, err = run_cli(capsys, "reconstruct", "--checkpoint", name, "--input", box, "--out", "x.ply")
        assert code == 2 and len(err) == 1 and err[0].startswith(f"error: {name}: not a PyTorch checkpoint file")
    assert not (tmp_path / "x.ply").exists()


# -- 3. a mesh larger than the memory ---------------------------------------------------------------------------


def test_affordable_refuses_above_half_the_memory_naming_the_request_and_the_limit(monkeypatch):
    monkeypatch.setattr(checks, "_physical_memory", lambda: 16 * GIB)
    checks.affordable(8 * GIB, "a request of half the memory")
    with pytest.raises(InputError) as info:
        checks.affordable(8 * GIB + 1, "a mesh of n_points=5 vertices")
    assert str(info.value) == (
        "a mesh of n_points=5 vertices needs about 8.0 GiB of memory, more than this machine "
        "can hold: the limit is 8.0 GiB (half of its 16.0 GiB); ask for less"
    )
    monkeypatch.setattr(checks, "_physical_memory", lambda: None)  # a system that cannot tell refuses nothing
    checks.affordable(10**15, "anything")


@pytest.mark.parametrize(
    "template, n_patches, n_points",
    [
        ("square", 25, 2500),
        ("square", 1, 10_001),
        ("sphere", 1, 2562),
        ("sphere", 1, 5000),
        ("mesh", 1, 42),
        ("mesh", 1, 3000),
    ],
)
def test_grid_bytes_counts_exactly_the_grid_vertices_and_faces_template_grid_lays_out(template, n_patches, n_points):
    sphere = trimesh.creation.icosphere(1)
    mesh = (sphere.vertices, sphere.faces[:-5]) if template == "mesh" else None  # open: its boundary adds edges
    grid, faces = template_grid(template, n_patches, n_points, mesh)
    n_vertices = grid.shape[0] * grid.shape[1]
    decoded = n_vertices * 3 * 4  # float32 [n, 3]
    assert (
        grid_bytes(template, n_patches, n_points, mesh)
        == grid.astype(np.float32).nbytes + decoded + np.asarray(faces, np.int64).nbytes
    )


@pytest.mark.parametrize("template, n_patches", [("square", 25), ("sphere", 1), ("mesh", 1)])
def test_template_grid_refuses_a_mesh_beyond_memory_before_allocating_it(monkeypatch, template, n_patches):
    monkeypatch.setattr(checks, "_physical_memory", lambda: 16 * GIB)
    for builder in ("patch_grid", "sphere_mesh", "mesh_grid"):
        monkeypatch.setattr(templates, builder, lambda *a, **k: pytest.fail("allocated before refusing"))
    mesh = (trimesh.creation.box().vertices, trimesh.creation.box().faces) if template == "mesh" else None
    with pytest.raises(InputError) as info:
        template_grid(template, n_patches, 2_000_000_000, mesh)
    assert str(info.value).startswith("a mesh of n_points=2000000000 vertices") and "GiB" in str(info.value)
    assert "the limit is 8.0 GiB (half of its 16.0 GiB)" in str(info.value)


def test_cli_reconstruct_with_two_billion_points_is_one_error_line_and_writes_nothing(
    capsys, tiny_ckpt, box, tmp_path, monkeypatch
):
    # the machine's memory is pinned so the test means the same on any host (and never allocates 100+ GiB)
    monkeypatch.setattr(checks, "_physical_memory", lambda: 16 * GIB)
    out = tmp_path / "x.ply"
    code, err = run_cli(
        capsys, "reconstruct", "--checkpoint", tiny_ckpt, "--input", box, "--out", out, "--points", 2_000_000_000
    )
    assert code == 2 and len(err) == 1
    assert err[0].startswith("error: a mesh of n_points=2000000000 vertices (square template, 2 patches) needs about ")
    assert err[0].endswith(
        "GiB of memory, more than this machine can hold: the limit is 8.0 GiB (half of its 16.0 GiB); ask for less"
    )
    assert files_in(tmp_path) == []


# -- 4. a mesh file with vertices and no faces ------------------------------------------------------------------


def test_load_mesh_says_a_file_of_vertices_without_faces_holds_no_faces(tmp_path):
    three = tmp_path / "x.obj"
    three.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(InputError) as info:
        load_mesh(three)
    assert str(info.value) == (
        f"{three}: 3 vertices and no faces: a mesh needs faces to sample a surface; give a "
        "mesh or a point cloud (.xyz/.npy/.ply)"
    )


def test_cli_reconstruct_of_an_obj_without_faces_is_one_error_line(capsys, tiny_ckpt, tmp_path):
    three = tmp_path / "x.obj"
    three.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    code, err = run_cli(
        capsys, "reconstruct", "--checkpoint", tiny_ckpt, "--input", three, "--out", tmp_path / "out.ply"
    )
    assert code == 2 and err == [
        f"error: {three}: 3 vertices and no faces: a mesh needs faces to sample a "
        "surface; give a mesh or a point cloud (.xyz/.npy/.ply)"
    ]
    assert files_in(tmp_path) == ["x.obj"]


def test_a_run_folder_on_a_read_only_file_system_is_one_error_naming_it(tmp_path, monkeypatch):
    import errno

    from atlasnet_lib.checks import OutputError
    from atlasnet_lib.runfolder import run_folder

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(Path, "mkdir", read_only)
    with pytest.raises(OutputError, match=f"{tmp_path / 'run'}: cannot write: read-only file system"):
        with run_folder(tmp_path / "run"):
            pass
    assert not (tmp_path / "run").exists()
