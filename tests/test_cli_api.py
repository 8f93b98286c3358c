"""The command line over the public API: reconstruct a folder, correspond, --texture, --up auto -- each bad input
one line ``error: ...`` (exit code 2), nothing of the user's written over, the rest of a folder done."""

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from atlasnet_lib.cli import main

pytestmark = pytest.mark.checkout  # the shipped networks of checkpoints/laptop

LAPTOP = Path(__file__).resolve().parents[1] / "checkpoints" / "laptop"
AE, POINTS, SVR = LAPTOP / "ae_5patches.pt", LAPTOP / "ae_points.pt", LAPTOP / "svr_25patches.pt"
FAST = ["--points", 2500]


def run(capsys, *args):
    capsys.readouterr()
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out.strip().splitlines(), captured.err.strip().splitlines()


def bounds(path) -> np.ndarray:
    return np.asarray(trimesh.load(path, force="mesh", process=False).bounds)


def overlaps(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(a[0] < b[1]) and np.all(b[0] < a[1]))


@pytest.fixture
def shapes(tmp_path):
    """A user's folder: two off-centre meshes, a file that is no mesh, and a note the network does not read."""
    folder = tmp_path / "shapes"
    folder.mkdir()
    trimesh.creation.box(extents=[3, 2, 1]).apply_translation([5, 0, 0]).export(folder / "box.obj")
    trimesh.creation.cylinder(0.5, 2).apply_translation([0, 0, -4]).export(folder / "can.stl")
    (folder / "broken.obj").write_bytes(b"\x00\x01 not a mesh \xff")
    (folder / "notes.md").write_text("what these are")
    return folder


def test_reconstruct_folder_reports_and_skips_an_unreadable_file_writes_the_rest_and_exits_2(capsys, shapes, tmp_path):
    out = tmp_path / "out"
    code, stdout, stderr = run(capsys, "reconstruct", "--checkpoint", AE, "--input", shapes, "--out", out, *FAST)
    assert code == 2
    assert len(stderr) == 1 and stderr[0].startswith("error: ") and "broken.obj" in stderr[0]
    lines = [line for line in stdout if not line.startswith("{")]
    assert len(lines) == 2 and lines[0].startswith("box.obj -> ") and lines[1].startswith("can.stl -> ")
    assert sorted(p.name for p in out.iterdir()) == ["box.ply", "can.ply", "report.json"]
    for name, mesh in (("box", "box.obj"), ("can", "can.stl")):  # each in its own file's frame
        assert overlaps(bounds(out / f"{name}.ply"), bounds(shapes / mesh))
    report = json.loads((out / "report.json").read_text())
    assert (report["written"], report["failed"], report["not_read"]) == (2, 1, ["notes.md"])
    errors = {Path(f["input"]).name: f.get("error") for f in report["files"]}
    assert errors["box.obj"] is None and errors["can.stl"] is None and "broken.obj" in errors["broken.obj"]
    assert json.loads(stdout[-1])["report"] == str(out / "report.json")


def test_reconstruct_folder_keeps_an_existing_output_as_that_files_error_unless_overwrite(capsys, shapes, tmp_path):
    (shapes / "broken.obj").unlink()
    out = tmp_path / "out"
    out.mkdir()
    (out / "box.obj").write_bytes(b"the user's own file")
    code, _, stderr = run(
        capsys, "reconstruct", "--checkpoint", AE, "--input", shapes, "--out", out, "--format", "obj", *FAST
    )
    assert code == 2 and len(stderr) == 1 and "box.obj already exists" in stderr[0]
    assert (out / "box.obj").read_bytes() == b"the user's own file" and (out / "can.obj").is_file()
    code, _, stderr = run(
        capsys, "reconstruct", "--checkpoint", AE, "--input", shapes, "--out", out, "--format", "obj", *FAST
    )
    assert code == 2 and "report.json already exists" in stderr[0]  # refused at once: nothing computed
    code, _, stderr = run(
        capsys,
        "reconstruct",
        "--checkpoint",
        AE,
        "--input",
        shapes,
        "--out",
        out,
        "--format",
        "obj",
        "--overwrite",
        *FAST,
    )
    assert code == 0 and stderr == [] and (out / "box.obj").read_bytes() != b"the user's own file"
    assert json.loads((out / "report.json").read_text())["failed"] == 0


def test_reconstruct_folder_refuses_the_input_folder_as_out_and_a_bad_format_at_once(capsys, shapes, tmp_path):
    before = sorted(p.name for p in shapes.iterdir())
    (tmp_path / "link").symlink_to(shapes)
    for out in (shapes, tmp_path / "link"):
        code, _, stderr = run(capsys, "reconstruct", "--checkpoint", AE, "--input", shapes, "--out", out, "--overwrite")
        assert code == 2 and len(stderr) == 1 and "is the --input folder" in stderr[0]
    code, _, stderr = run(
        capsys, "reconstruct", "--checkpoint", AE, "--input", shapes, "--out", tmp_path / "o", "--format", "abc"
    )
    assert code == 2 and len(stderr) == 1 and "--format abc" in stderr[0] and "accepted:" in stderr[0]
    assert sorted(p.name for p in shapes.iterdir()) == before and not (tmp_path / "o").exists()
    code, _, stderr = run(
        capsys,
        "reconstruct",
        "--checkpoint",
        AE,
        "--input",
        shapes / "box.obj",
        "--out",
        tmp_path / "o.ply",
        "--format",
        "obj",
    )
    assert code == 2 and len(stderr) == 1 and "--format names the outputs' suffix with --input DIR" in stderr[0]


def test_correspond_writes_the_map_and_both_meshes_and_keeps_an_existing_output(capsys, shapes, tmp_path):
    out = tmp_path / "map"
    args = ["correspond", shapes / "box.obj", shapes / "can.stl", "--checkpoint", AE, "--out", out, *FAST]
    code, stdout, stderr = run(capsys, *args, "--refine", 2)
    assert code == 0, stderr
    summary = json.loads(stdout[-1])
    assert sorted(p.name for p in out.iterdir()) == ["a.ply", "b.ply", "map.npz"]
    landed = np.load(out / "map.npz")
    assert landed["points_a"].shape == landed["points_b"].shape == (summary["n_points"], 3)
    assert overlaps(bounds(out / "b.ply"), bounds(shapes / "can.stl"))  # B's mesh in B's frame
    assert sum("refinement (" in line for line in stderr) == 2
    before = (out / "map.npz").read_bytes()
    code, _, stderr = run(capsys, *args)
    assert code == 2 and len(stderr) == 1 and "already exists" in stderr[0] and "--overwrite" in stderr[0]
    assert (out / "map.npz").read_bytes() == before


def test_correspond_of_an_image_and_a_mesh_is_one_error_line_and_writes_nothing(capsys, shapes, tmp_path):
    Image.fromarray(np.zeros((64, 64, 4), np.uint8)).save(tmp_path / "view.png")
    for ckpt, message in ((AE, "not an image"), (SVR, "a single-view network reads images")):
        code, _, stderr = run(
            capsys,
            "correspond",
            tmp_path / "view.png",
            shapes / "box.obj",
            "--checkpoint",
            ckpt,
            "--out",
            tmp_path / "map",
            *FAST,
        )
        assert code == 2 and len(stderr) == 1 and message in stderr[0] and "Traceback" not in stderr[0]
    assert not (tmp_path / "map").exists()


def test_texture_writes_a_textured_glb_and_keeps_an_existing_one(capsys, shapes, tmp_path):
    out = tmp_path / "box.glb"
    args = ["reconstruct", "--checkpoint", AE, "--input", shapes / "box.obj", "--out", out, "--texture", "slim", *FAST]
    code, stdout, stderr = run(capsys, *args)
    assert code == 0, stderr
    assert json.loads(stdout[-1])["texture"]["method"] == "slim"
    scene = trimesh.load(out)
    mesh = next(iter(scene.geometry.values()))
    assert mesh.visual.uv is not None and overlaps(np.asarray(mesh.bounds), bounds(shapes / "box.obj"))
    before = out.read_bytes()
    code, _, stderr = run(capsys, *args)
    assert code == 2 and len(stderr) == 1 and "already exists" in stderr[0]
    assert out.read_bytes() == before


@pytest.mark.parametrize(
    "ckpt, out, message",
    [
        (POINTS, "cloud.glb", "decodes a point cloud, with no faces to texture"),
        (AE, "box.ply", "--texture writes a textured binary glTF"),
    ],
)
def test_texture_that_cannot_be_written_is_one_line_before_any_work(capsys, shapes, tmp_path, ckpt, out, message):
    code, stdout, stderr = run(
        capsys,
        "reconstruct",
        "--checkpoint",
        ckpt,
        "--input",
        shapes / "box.obj",
        "--out",
        tmp_path / out,
        "--texture",
        "xatlas",
        *FAST,
    )
    assert code == 2 and stdout == [] and len(stderr) == 1 and message in stderr[0]
    assert list(tmp_path.iterdir()) == [shapes]


def test_up_auto_finds_a_z_up_files_frame_and_answers_in_it(capsys, tmp_path):
    pytest.importorskip("atlasnet_lib.orientation", reason="atlasnet_lib.orientation (--up auto) is not there yet")
    lying = (
        trimesh.creation.box(extents=[2, 1, 0.6])
        .apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
        .apply_translation([0, 3, 0])
    )
    lying.export(tmp_path / "zup.obj")
    code, stdout, stderr = run(
        capsys,
        "reconstruct",
        "--checkpoint",
        AE,
        "--input",
        tmp_path / "zup.obj",
        "--out",
        tmp_path / "o.ply",
        "--up",
        "auto",
        *FAST,
    )
    assert code == 0, stderr
    assert json.loads(stdout[-1])["frame"]["how"] == "auto" and any("orientation (--up auto" in line for line in stderr)
    assert overlaps(bounds(tmp_path / "o.ply"), bounds(tmp_path / "zup.obj"))
    code, _, stderr = run(
        capsys,
        "reconstruct",
        "--checkpoint",
        AE,
        "--input",
        tmp_path / "zup.obj",
        "--out",
        tmp_path / "p.ply",
        "--up",
        "auto",
        "--front",
        "-y",
    )
    assert code == 2 and len(stderr) == 1 and "front" in stderr[0]
