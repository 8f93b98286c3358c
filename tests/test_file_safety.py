"""Never lose a user's file: reconstruct's output path, train's run folder and its lock, and the input frame."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from helpers import Blobs, tiny, tiny_args

from atlasnet_lib.cli import main
from atlasnet_lib.inputs import UP_SHARE, frame_rotation, read_input, up_shares
from atlasnet_lib.runfolder import LOCK_FILE, MARKER, RunFolderError, run_folder
from atlasnet_lib.training import train

REPO = Path(__file__).resolve().parents[1]
# A smaller network than helpers.tiny's, for runs that only have to write their files.
SMALL = dict(
    n_patches=2, n_points=100, n_input_points=200, latent_dim=16, decoder_widths=(16, 16), encoder_widths=(16, 16)
)
TINY = tiny_args(**SMALL, epochs=2, lr_steps=(1,))


def small(**kw):
    """SMALL for one epoch on the laptop preset's own cosine schedule."""
    return tiny(**{**SMALL, "baseline_widths": (16, 16), "epochs": 1, "lr_steps": (), "lr_schedule": "cosine", **kw})


@pytest.fixture(scope="module")
def atlas_ckpt(tmp_path_factory):
    out = tmp_path_factory.mktemp("atlas")
    train(small(), Blobs(8, 0, n_points=100), None, out, progress=False)
    return out / "checkpoint.pt"


@pytest.fixture(scope="module")
def points_ckpt(tmp_path_factory):
    out = tmp_path_factory.mktemp("points")
    train(small(model="points"), Blobs(8, 0, n_points=100), None, out, progress=False)
    return out / "checkpoint.pt"


@pytest.fixture
def cow(tmp_path):
    """A user's mesh, off-centre and not unit-sized."""
    path = tmp_path / "cow.obj"
    trimesh.creation.box(extents=[3, 2, 1]).apply_translation([5, 0, 0]).export(path)
    return path


def run(capsys, *args):
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def reconstruct(capsys, ckpt, src, out, *extra):
    return run(capsys, "reconstruct", "--checkpoint", ckpt, "--input", src, "--out", out, "--points", 400, *extra)


def temp_files(folder):
    return [p.name for p in Path(folder).iterdir() if p.name.startswith(".")]


# --- reconstruct: the output path --------------------------------------------------------------------------------


def test_reconstruct_refuses_out_that_is_the_input_even_with_overwrite(capsys, atlas_ckpt, cow):
    before = cow.read_bytes()
    link = cow.with_name("link_to_cow.obj")
    link.symlink_to(cow)
    for out in (cow, link, cow.parent / ".." / cow.parent.name / cow.name):
        code, _, err = reconstruct(capsys, atlas_ckpt, cow, out, "--overwrite")
        assert code == 2 and "is the input or checkpoint file" in err and len(err.strip().splitlines()) == 1
    assert cow.read_bytes() == before and temp_files(cow.parent) == []


def test_reconstruct_refuses_out_that_is_the_checkpoint(capsys, atlas_ckpt, cow):
    before = atlas_ckpt.read_bytes()
    code, _, err = reconstruct(capsys, atlas_ckpt, cow, atlas_ckpt, "--overwrite")
    assert code == 2 and f"--out: {atlas_ckpt} is the input or checkpoint file" in err
    assert atlas_ckpt.read_bytes() == before


def test_reconstruct_keeps_an_existing_output_unless_overwrite(capsys, atlas_ckpt, cow, tmp_path):
    mine = tmp_path / "mine.ply"
    mine.write_bytes(b"the user's own file")
    code, _, err = reconstruct(capsys, atlas_ckpt, cow, mine)
    assert code == 2 and "already exists" in err and "--overwrite" in err
    assert mine.read_bytes() == b"the user's own file"
    code, out, _ = reconstruct(capsys, atlas_ckpt, cow, mine, "--overwrite")
    assert code == 0 and json.loads(out)["n_vertices"] >= 400
    assert len(trimesh.load(mine, force="mesh", process=False).vertices) >= 400
    assert temp_files(tmp_path) == []


def test_reconstruct_crash_while_writing_leaves_the_old_file_whole_and_no_temp(
    capsys, atlas_ckpt, cow, tmp_path, monkeypatch
):
    mine = tmp_path / "mine.ply"
    mine.write_bytes(b"the previous result")

    def half_then_crash(self, file_obj=None, file_type=None, **kw):
        Path(file_obj).write_bytes(b"ply\nformat binary_little_endian 1.0\n")  # half a file, then the crash
        raise OSError("disk full")

    monkeypatch.setattr(trimesh.Trimesh, "export", half_then_crash)
    with pytest.raises(OSError, match="disk full"):
        reconstruct(capsys, atlas_ckpt, cow, mine, "--overwrite")
    with pytest.raises(OSError, match="disk full"):
        reconstruct(capsys, atlas_ckpt, cow, tmp_path / "new.ply")
    assert mine.read_bytes() == b"the previous result"
    assert not (tmp_path / "new.ply").exists() and temp_files(tmp_path) == []


def test_reconstruct_names_a_folder_given_as_input_out_or_checkpoint(capsys, atlas_ckpt, cow, tmp_path):
    folder = tmp_path / "shapes"
    folder.mkdir()
    code, _, err = reconstruct(capsys, atlas_ckpt, folder, tmp_path / "o.ply")  # a folder's outputs go to a folder
    assert code == 2 and f"--input {folder} is a folder: --out names the folder of the outputs" in err
    code, _, err = reconstruct(capsys, atlas_ckpt, folder, tmp_path / "outputs")
    assert code == 2 and f"--input {folder}: no file that" in err and not (tmp_path / "outputs").exists()
    code, _, err = reconstruct(capsys, atlas_ckpt, cow, folder)
    assert code == 2 and f"--out: {folder} is a folder" in err
    code, _, err = reconstruct(capsys, atlas_ckpt.parent, cow, tmp_path / "o.ply")
    assert code == 2 and "is a folder, not a checkpoint file" in err and str(atlas_ckpt) in err
    assert not (tmp_path / "o.ply").exists()


def test_reconstruct_lists_the_accepted_output_formats(capsys, atlas_ckpt, points_ckpt, cow, tmp_path):
    code, _, err = reconstruct(capsys, atlas_ckpt, cow, tmp_path / "o.abc")
    assert code == 2 and "accepted: .glb, .npy, .obj, .off, .ply, .stl, .xyz" in err
    code, _, err = reconstruct(capsys, points_ckpt, cow, tmp_path / "o.stl")
    assert code == 2 and "point cloud" in err and "accepted: .npy, .obj, .ply, .xyz" in err
    assert list(tmp_path.glob("o.*")) == []


@pytest.mark.parametrize("which", ["atlas", "points"])
@pytest.mark.parametrize("suffix", [".xyz", ".npy"])
def test_reconstruct_writes_points_as_xyz_and_npy(capsys, atlas_ckpt, points_ckpt, cow, tmp_path, which, suffix):
    ckpt = atlas_ckpt if which == "atlas" else points_ckpt
    code, out, err = reconstruct(capsys, ckpt, cow, tmp_path / f"o{suffix}")
    assert code == 0, err
    report = json.loads(out)
    points = np.load(tmp_path / "o.npy") if suffix == ".npy" else np.loadtxt(tmp_path / "o.xyz")
    assert points.shape == (report.get("n_vertices", report.get("n_points")), 3)
    assert np.linalg.norm(points.mean(0) - [5, 0, 0]) < 3  # in the input's frame, not about the origin


# --- the input frame ---------------------------------------------------------------------------------------------


def test_frame_rotation_is_none_by_default_and_proper_otherwise():
    assert frame_rotation() is None and frame_rotation("y", "-z") is None and frame_rotation("y", "z", "humans") is None
    R = frame_rotation("z", "-y")  # Blender's frame for an object: Z up, facing -Y
    assert np.linalg.det(R) == 1 and (R @ [0, 0, 1] == [0, 1, 0]).all() and (R @ [0, -1, 0] == [0, 0, -1]).all()
    assert (frame_rotation("z") @ [0, 0, 1] == [0, 1, 0]).all()
    with pytest.raises(ValueError, match="parallel"):
        frame_rotation("z", "-z")


def test_up_and_front_rotate_the_input_in_and_the_output_back_onto_it(capsys, atlas_ckpt, tmp_path):
    cloud = trimesh.creation.box(extents=[3, 2, 1]).apply_translation([5, 1, 0]).sample(3000, seed=0)
    R = frame_rotation("z", "-y")
    np.save(tmp_path / "canonical.npy", cloud)
    np.save(tmp_path / "blender.npy", cloud @ R)  # the same shape as a Z-up file facing -Y
    assert reconstruct(capsys, atlas_ckpt, tmp_path / "canonical.npy", tmp_path / "a.ply")[0] == 0
    code, out, err = reconstruct(
        capsys, atlas_ckpt, tmp_path / "blender.npy", tmp_path / "b.ply", "--up", "z", "--front", "-y"
    )
    assert code == 0, err
    assert json.loads(out)["frame"] == {"up": "z", "front": "-y", "how": "given"}
    a = trimesh.load(tmp_path / "a.ply", process=False).vertices
    b = trimesh.load(tmp_path / "b.ply", process=False).vertices
    np.testing.assert_allclose(b @ R.T, a, atol=1e-4)  # the same reconstruction, in the file's own frame


def test_frame_options_are_a_no_op_when_they_name_the_networks_frame(capsys, atlas_ckpt, cow, tmp_path):
    assert reconstruct(capsys, atlas_ckpt, cow, tmp_path / "a.ply")[0] == 0
    assert reconstruct(capsys, atlas_ckpt, cow, tmp_path / "b.ply", "--up", "y", "--front", "-z")[0] == 0
    assert (tmp_path / "a.ply").read_bytes() == (tmp_path / "b.ply").read_bytes()


def test_a_shape_flatter_along_y_than_any_training_object_gets_a_notice_suggesting_up(capsys, atlas_ckpt, tmp_path):
    # a screen-like slab lying on its back, as a Z-up file would hold it: thin along Y
    lying = tmp_path / "screen.obj"
    trimesh.creation.box(extents=[1.0, 0.03, 0.7]).export(lying)
    code, _, err = reconstruct(capsys, atlas_ckpt, lying, tmp_path / "o.ply")
    notices = [line for line in err.splitlines() if line.startswith("notice:")]
    assert code == 0 and len(notices) == 1 and "--up z" in notices[0] and "nothing was rotated" in notices[0]
    code, _, err = reconstruct(capsys, atlas_ckpt, lying, tmp_path / "p.ply", "--up", "z")
    assert code == 0 and "notice:" not in err
    standing = tmp_path / "standing.obj"
    trimesh.creation.box(extents=[1.0, 0.7, 0.03]).export(standing)
    assert "notice:" not in reconstruct(capsys, atlas_ckpt, standing, tmp_path / "q.ply")[2]


def test_up_share_heuristic_flags_lying_human_bodies_and_no_upright_test_body(data_caches, tmp_path):
    from atlasnet_lib.data import HumansDataset

    test = HumansDataset(split="test", n_points=2500)
    shares = up_shares(test)
    assert shares.min() > UP_SHARE["humans"]["min"] - 0.05  # the reference holds on bodies it was not measured on
    for i in range(0, len(test), 10):
        V, F = test.raw_mesh(i)
        trimesh.Trimesh(V, F, process=False).export(tmp_path / "upright.ply")
        trimesh.Trimesh(V @ frame_rotation("z").astype(float), F, process=False).export(tmp_path / "lying.ply")
        assert not read_input(tmp_path / "upright.ply", "points", trained_on="humans").notices
        lying = read_input(tmp_path / "lying.ply", "points", trained_on="humans").notices
        assert len(lying) == 1 and "--up z" in lying[0]
        assert not read_input(tmp_path / "lying.ply", "points", up="z", trained_on="humans").notices


# --- train: the run folder ---------------------------------------------------------------------------------------


def test_train_refuses_a_folder_of_the_users_files_and_leaves_it_untouched(capsys, tmp_path):
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "history.csv").write_text("my,own\n1,2\n")
    (folder / "notes.txt").write_text("keep me")
    code, _, err = run(capsys, "train", "--data", "folder:/does/not/matter", "--out", folder, *TINY)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "history.csv, notes.txt" in err and "not from an atlasnet_lib training run" in err
    assert sorted(p.name for p in folder.iterdir()) == ["history.csv", "notes.txt"]
    assert (folder / "history.csv").read_text() == "my,own\n1,2\n"
    with pytest.raises(RunFolderError, match="notes.txt"):
        train(small(), Blobs(8, 0, n_points=100), None, folder, progress=False)
    assert sorted(p.name for p in folder.iterdir()) == ["history.csv", "notes.txt"]


def test_train_refuses_a_file_as_out_and_a_foreign_checkpoint(capsys, tmp_path):
    (tmp_path / "f").write_text("x")
    code, _, err = run(capsys, "train", "--out", tmp_path / "f", *TINY)
    assert code == 2 and "is a file, not a folder" in err and (tmp_path / "f").read_text() == "x"
    other = tmp_path / "other"
    other.mkdir()
    (other / "checkpoint.pt").write_bytes(b"someone else's model")
    (other / "history.json").write_text("[]")
    with pytest.raises(RunFolderError, match="checkpoint.pt, history.json"):
        train(small(), Blobs(8, 0, n_points=100), None, other, progress=False)
    assert (other / "checkpoint.pt").read_bytes() == b"someone else's model"


def test_train_marks_its_folder_and_resumes_into_it(tmp_path, capsys):
    out = tmp_path / "new" / "run"
    first = train(small(epochs=2), Blobs(8, 0, n_points=100), None, out, progress=False, stop_after_epochs=1)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["checkpoint.pt", "history.csv", "history.json", MARKER, LOCK_FILE]
    )
    assert (out / LOCK_FILE).read_text() == ""  # released: nothing for the next run to take over
    resumed = train(small(epochs=2), Blobs(8, 0, n_points=100), None, out, progress=False)
    assert len(first.history) == 1 and [r["epoch"] for r in resumed.history] == [1, 2]
    assert "notice" not in capsys.readouterr().err


def test_train_adopts_a_run_folder_of_an_older_version_without_a_marker(tmp_path, capsys):
    train(small(epochs=2), Blobs(8, 0, n_points=100), None, tmp_path, progress=False, stop_after_epochs=1)
    (tmp_path / MARKER).unlink()
    (tmp_path / LOCK_FILE).unlink()  # as an older version left it: checkpoint.pt, history.csv, history.json
    resumed = train(small(epochs=2), Blobs(8, 0, n_points=100), None, tmp_path, progress=False)
    assert [r["epoch"] for r in resumed.history] == [1, 2] and (tmp_path / MARKER).is_file()
    assert "an earlier run of this project" in capsys.readouterr().err


def test_a_stale_lock_of_a_dead_process_is_taken_over_with_a_notice(tmp_path, capsys):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    with run_folder(tmp_path):
        pass
    (tmp_path / LOCK_FILE).write_text(f"{dead.pid}\n")  # as a killed run leaves it
    train(small(), Blobs(8, 0, n_points=100), None, tmp_path, progress=False)
    assert f"taking over the stale lock of process {dead.pid} (no longer running)" in capsys.readouterr().err
    assert (tmp_path / LOCK_FILE).read_text() == ""


@pytest.mark.slow
def test_a_second_train_on_a_folder_in_use_is_refused_and_a_killed_runs_lock_is_taken_over(boxes_and_cans, tmp_path):
    out = tmp_path / "run"
    args = [
        sys.executable,
        "-m",
        "atlasnet_lib",
        "train",
        "--data",
        f"folder:{boxes_and_cans}",
        "--out",
        str(out),
        "--quiet",
        "--no-eval",
        *tiny_args(**SMALL, epochs=100000, lr_steps=(1,)),
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    first = subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        lock, deadline = out / LOCK_FILE, time.time() + 300
        while (
            time.time() < deadline
            and first.poll() is None
            and not (lock.is_file() and lock.read_text().strip() == str(first.pid))
        ):
            time.sleep(0.05)
        assert lock.read_text().strip() == str(first.pid), "the first run never took the lock"
        second = subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
        assert second.returncode == 2
        assert second.stderr.strip().splitlines() == [
            f"error: {out} is in use by process {first.pid} (a training run holds {lock})"
        ]
        assert first.poll() is None  # the first run goes on
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()
    third = subprocess.run(
        [*args, "--stop-after-epochs", "1"], cwd=REPO, env=env, capture_output=True, text=True, timeout=300
    )
    assert third.returncode == 0, third.stderr[-2000:]
    assert f"taking over the stale lock of process {first.pid} (no longer running)" in third.stderr


def test_atomic_writes_give_new_files_the_umask_mode_and_keep_an_existing_files_mode(tmp_path):
    import os

    from atlasnet_lib.files import atomic_write

    umask = os.umask(0o022)
    try:
        new = atomic_write(tmp_path / "new.txt", lambda t: open(t, "w").write("a"))
        assert new.stat().st_mode & 0o777 == 0o644
        kept = tmp_path / "kept.txt"
        kept.write_text("old")
        kept.chmod(0o640)
        atomic_write(kept, lambda t: open(t, "w").write("b"))
        assert kept.stat().st_mode & 0o777 == 0o640 and kept.read_text() == "b"
    finally:
        os.umask(umask)
