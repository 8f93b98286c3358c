"""The command line: train / evaluate / reconstruct, torchrun with 2 processes, and clear errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from helpers import tiny_args
from PIL import Image

from atlasnet_lib.config import preset
from atlasnet_lib.training import train

REPO = Path(__file__).resolve().parents[1]
TINY = tiny_args()


def run_cli(*args, cwd=REPO, timeout=600):
    proc = subprocess.run(
        [sys.executable, "-m", "atlasnet_lib", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
    )
    return proc


def last_json(proc):
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def mesh_folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("meshes")
    makers = {
        "boxes": lambda i: trimesh.creation.box(extents=[1 + 0.2 * i, 1, 0.5]),
        "balls": lambda i: trimesh.creation.icosphere(2, radius=1 + 0.1 * i),
        "cans": lambda i: trimesh.creation.cylinder(0.5, 1 + 0.3 * i),
    }
    for cat, make in makers.items():
        (root / cat).mkdir()
        for i in range(5):
            make(i).export(root / cat / f"{cat}{i}.obj")
    return root


@pytest.fixture(scope="module")
def trained(mesh_folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    result = last_json(run_cli("train", "--data", f"folder:{mesh_folder}", "--out", out, "--quiet", *TINY))
    return out, result


@pytest.mark.slow
def test_cli_train_writes_checkpoint_and_evaluate_reproduces_its_test_chamfer(trained, mesh_folder):
    out, result = trained
    assert result["epochs"] == 3 and (out / "checkpoint.pt").is_file() and (out / "history.csv").is_file()
    ev = last_json(run_cli("evaluate", "--checkpoint", out / "checkpoint.pt", "--data", f"folder:{mesh_folder}"))
    assert ev["n_shapes"] == 3  # 1 of 5 per category is test
    assert ev["chamfer_x1e3"] == pytest.approx(result["test_chamfer"] * 1e3, rel=1e-6)


@pytest.mark.slow
def test_evaluate_defaults_to_the_data_and_categories_the_run_was_trained_on(mesh_folder, tmp_path):
    out = tmp_path / "run"
    result = last_json(
        run_cli(
            "train", "--data", f"folder:{mesh_folder}", "--categories", "boxes,cans", "--out", out, "--quiet", *TINY
        )
    )
    ev = last_json(run_cli("evaluate", "--checkpoint", out / "checkpoint.pt"))
    assert (ev["data"], ev["categories"], ev["n_shapes"]) == (f"folder:{mesh_folder}", ["boxes", "cans"], 2)
    assert ev["chamfer_x1e3"] == pytest.approx(result["test_chamfer"] * 1e3, rel=1e-6)
    # explicit options win: all three categories of the folder, and no note since the data is the recorded one
    proc = run_cli(
        "evaluate",
        "--checkpoint",
        out / "checkpoint.pt",
        "--data",
        f"folder:{mesh_folder}",
        "--categories",
        "boxes,balls,cans",
    )
    assert last_json(proc)["n_shapes"] == 3 and "note:" not in proc.stderr


@pytest.mark.slow
def test_evaluate_on_other_data_than_recorded_says_so(trained, tmp_path):
    out, _ = trained
    other = tmp_path / "other" / "boxes"
    other.mkdir(parents=True)
    for i in range(5):
        trimesh.creation.box(extents=[1, 1 + 0.1 * i, 0.5]).export(other / f"b{i}.obj")
    proc = run_cli("evaluate", "--checkpoint", out / "checkpoint.pt", "--data", f"folder:{other.parent}")
    assert last_json(proc)["data"] == f"folder:{other.parent}"
    assert "was trained on --data folder:" in proc.stderr
    assert f"evaluating on --data folder:{other.parent}" in proc.stderr


@pytest.mark.slow
def test_evaluate_names_the_recorded_data_when_it_is_gone(mesh_folder, tmp_path):
    import shutil

    data = tmp_path / "meshes"
    shutil.copytree(mesh_folder, data)
    out = tmp_path / "run"
    last_json(run_cli("train", "--data", f"folder:{data}", "--out", out, "--quiet", *TINY))
    shutil.rmtree(data)
    proc = run_cli("evaluate", "--checkpoint", out / "checkpoint.pt")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert f"{data} is not a folder" in proc.stderr and "records it was trained on; pass --data" in proc.stderr


def test_a_checkpoints_record_comes_from_its_record_entry_or_from_what_an_older_one_holds(tmp_path):
    from atlasnet_lib.checkpoints import network_record
    from atlasnet_lib.record import NetworkRecord

    path = tmp_path / "net.pt"
    config = {"template_mesh": ""}
    new = NetworkRecord(data="humans", categories=["a"], frame="humans", precision="fp32").to_dict()
    assert network_record({"config": config, "record": new}, path) == NetworkRecord(
        name="net", checkpoint=str(path), data="humans", categories=["a"], frame="humans", precision="fp32"
    )
    old = network_record({"config": config, "precision": "bf16", "metadata": {"data_spec": "faust:/x"}}, path)
    assert (old.data, old.frame, old.precision, old.categories) == ("faust:/x", "humans", "bf16", None)
    # a shipped network: the JSON record beside it says how it was made and, for the older ones, the categories
    path.with_suffix(".json").write_text('{"name": "shipped", "categories": ["car"], "steps": 3}')
    shipped = network_record({"config": config, "metadata": {"data_spec": "objects"}}, path)
    assert (shipped.name, shipped.categories, shipped.training["steps"]) == ("shipped", ["car"], 3)
    assert network_record({"config": config}, path).data is None  # written by train() without metadata


@pytest.mark.slow
def test_cli_train_resumes_instead_of_restarting(trained, mesh_folder):
    out, _ = trained
    again = last_json(run_cli("train", "--data", f"folder:{mesh_folder}", "--out", out, "--quiet", *TINY))
    history = json.loads((out / "history.json").read_text())
    assert again["epochs"] == 3 and len(history) == 3  # nothing left to train: no epoch repeated


@pytest.mark.slow
def test_torchrun_worker_with_bad_input_fails_the_run_with_its_message(tmp_path):
    torchrun = Path(sys.executable).with_name("torchrun")
    proc = subprocess.run(
        [
            str(torchrun),
            "--standalone",
            "--nproc_per_node",
            "2",
            "-m",
            "atlasnet_lib",
            "train",
            "--data",
            f"folder:{tmp_path / 'missing'}",
            "--out",
            str(tmp_path / "run"),
            "--quiet",
            *TINY,
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=600,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert proc.returncode != 0 and "is not a folder" in proc.stderr


@pytest.mark.slow
def test_torchrun_two_processes_train_with_ddp(mesh_folder, tmp_path):
    torchrun = Path(sys.executable).with_name("torchrun")
    # faulthandler: a worker that aborts prints every thread's Python stack, so a failure says where it happened
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONFAULTHANDLER": "1"}
    proc = subprocess.run(
        [
            str(torchrun),
            "--standalone",
            "--nproc_per_node",
            "2",
            "-m",
            "atlasnet_lib",
            "train",
            "--data",
            f"folder:{mesh_folder}",
            "--out",
            str(tmp_path),
            "--quiet",
            *tiny_args(batch_size=2),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=600,
        env=env,
    )
    assert proc.returncode == 0, f"{proc.stderr[:4000]}\n...\n{proc.stderr[-2000:]}\nstdout: {proc.stdout[-1000:]}"
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert len(lines) == 1  # only rank 0 reports
    history = json.loads((tmp_path / "history.json").read_text())
    assert len(history) == 3 and all(np.isfinite(r["train_chamfer"]) for r in history)
    # 12 training shapes, batch 2 per process, 2 processes: 3 steps per epoch per process, 6 batches counted.
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert ckpt["optimizer"]["state"][0]["step"].item() == 3 * 3


@pytest.mark.parametrize(
    "make_input, suffix",
    [
        (lambda p, m: m.export(p), ".obj"),
        (lambda p, m: np.save(p, m.sample(2000)), ".npy"),
        (lambda p, m: np.savetxt(p, m.sample(800)), ".xyz"),
        (lambda p, m: trimesh.PointCloud(m.sample(3000)).export(p), ".ply"),
    ],
)
@pytest.mark.slow
def test_cli_reconstruct_from_mesh_and_point_cloud_files(trained, tmp_path, make_input, suffix):
    out, _ = trained
    src = tmp_path / f"input{suffix}"
    shape = trimesh.creation.box(extents=[4, 2, 1])
    shape.apply_translation([10, 0, 0])
    make_input(src, shape)
    res = last_json(
        run_cli(
            "reconstruct",
            "--checkpoint",
            out / "checkpoint.pt",
            "--input",
            src,
            "--out",
            tmp_path / "rec.ply",
            "--points",
            4000,
        )
    )
    mesh = trimesh.load(tmp_path / "rec.ply", force="mesh", process=False)
    assert len(mesh.vertices) == res["n_vertices"] >= 4000
    # Output is put back in the input's frame: centred near the input's centre, not at the origin.
    assert np.linalg.norm(mesh.vertices.mean(0) - [10, 0, 0]) < 2.0


def _tiny_single_view_run(folder):
    """A single-view network trained for one epoch on random images; returns its checkpoint in ``folder``."""
    cfg = preset(
        "laptop",
        encoder="resnet18",
        image_size=32,
        n_patches=2,
        n_points=100,
        latent_dim=32,
        decoder_widths=(32, 16),
        batch_size=2,
        epochs=1,
    )

    class Items(torch.utils.data.Dataset):
        def __len__(self):
            return 4

        def __getitem__(self, i):
            return {"points": torch.rand(100, 3), "image": torch.rand(3, 32, 32)}

    train(cfg, Items(), None, folder, progress=False)
    return folder / "checkpoint.pt"


@pytest.mark.slow
def test_cli_reconstruct_from_image_with_single_view_model(tmp_path):
    _tiny_single_view_run(tmp_path)
    Image.fromarray((np.random.default_rng(0).random((137, 137, 4)) * 255).astype(np.uint8)).save(tmp_path / "v.png")
    res = last_json(
        run_cli(
            "reconstruct",
            "--checkpoint",
            tmp_path / "checkpoint.pt",
            "--input",
            tmp_path / "v.png",
            "--out",
            tmp_path / "rec.obj",
            "--points",
            500,
        )
    )
    assert res["n_vertices"] >= 500
    Image.fromarray(np.zeros((64, 64), np.uint8)).save(tmp_path / "grey.png")  # greyscale is expanded to RGB
    assert (
        last_json(
            run_cli(
                "reconstruct",
                "--checkpoint",
                tmp_path / "checkpoint.pt",
                "--input",
                tmp_path / "grey.png",
                "--out",
                tmp_path / "rec2.obj",
            )
        )["n_vertices"]
        > 0
    )
    for name, data in [("not_image.png", b"hello world"), ("tiny.png", None)]:
        path = tmp_path / name
        if data is None:
            Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(path)
        else:
            path.write_bytes(data)
        proc = run_cli(
            "reconstruct", "--checkpoint", tmp_path / "checkpoint.pt", "--input", path, "--out", tmp_path / "bad.obj"
        )
        assert proc.returncode == 2 and name in proc.stderr and "Traceback" not in proc.stderr
        assert not (tmp_path / "bad.obj").exists()


@pytest.mark.slow
def test_cli_reconstruct_refines_an_image_to_its_silhouette_with_the_renders_camera(tmp_path):
    from atlasnet_lib.viz import raycast

    ckpt = _tiny_single_view_run(tmp_path)
    box = trimesh.creation.box(extents=[1.5, 0.6, 0.8])
    views = [(30.0, 25.0), (120.0, 28.0)]
    images, _ = raycast.render_views(box.vertices, box.faces, views=views, size=48)
    renders = tmp_path / "rendering"
    from atlasnet_lib.data import formats

    formats.write_renders(renders, images, views, raycast.metadata_lines(views))
    proc = run_cli(
        "reconstruct", "--checkpoint", ckpt, "--input", renders / "01.png", "--out", tmp_path / "a.obj", "--refine", 15
    )
    report = last_json(proc)["refinement"]
    assert report["camera"][:2] == [120.0, 28.0] and report["camera_from"].endswith("rendering_metadata.txt row 1")
    assert report["silhouette_after"] < report["silhouette_before"] and report["steps"] == 15
    assert "to the silhouette" in proc.stderr and (tmp_path / "a.obj").is_file()
    Image.fromarray(images[1]).save(tmp_path / "box.png")  # no metadata beside it: the camera comes from --view
    assert last_json(
        run_cli(
            "reconstruct",
            "--checkpoint",
            ckpt,
            "--input",
            tmp_path / "box.png",
            "--out",
            tmp_path / "b.obj",
            "--refine",
            3,
            "--view",
            "120,28",
        )
    )["refinement"]["camera"] == [120.0, 28.0]
    Image.fromarray(images[1][..., :3]).save(tmp_path / "opaque.png")
    for extra, message in [
        (["--input", tmp_path / "box.png"], "give view=(AZIMUTH, ELEVATION)"),
        (["--input", tmp_path / "box.png", "--view", "north"], "expected AZIMUTH,ELEVATION"),
        (["--input", tmp_path / "opaque.png", "--view", "0,25"], "marks every pixel"),
        (["--input", renders / "00.png", "--refine-decoder"], "moves only the code"),
    ]:
        proc = run_cli("reconstruct", "--checkpoint", ckpt, "--out", tmp_path / "bad.obj", "--refine", 3, *extra)
        assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
        assert not (tmp_path / "bad.obj").exists()
    proc = run_cli(
        "reconstruct",
        "--checkpoint",
        ckpt,
        "--input",
        renders / "00.png",
        "--out",
        tmp_path / "c.obj",
        "--view",
        "0,25",
    )
    assert proc.returncode == 2 and "without --refine it is unused" in proc.stderr


BAD_INPUTS = {
    "empty.ply": (b"", "empty"),
    "random.obj": (os.urandom(3000), ""),
    "random.ply": (os.urandom(3000), "not a PLY file"),
    "truncated.ply": (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\n"
        b"property float y\nproperty float z\nelement face 50\nproperty list uchar int vertex_indices\n"
        b"end_header\n" + b"\x00" * 40,
        "",
    ),
    "nan.xyz": (b"nan 0 0\n1 2 3\n4 5 6\n7 8 1\n", "NaN or Inf"),
    "two.xyz": (b"0 0 0\n1 1 1\n", "at least 3 points"),
    "one.xyz": (b"0.5 0.2 0.1\n", "at least 3 points"),
    "nan_vertex.obj": (b"v 0 0 0\nv 1 0 0\nv 0 nan 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n", "non-finite"),
    "flat.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n", "degenerate"),
    "nofaces.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", ""),
    "empty.npy": (None, "at least 3 points"),
    "shape.npy": ("wrongshape", "points must be [N, 3]"),
    "pic.png": (None, "not an image"),
    "data.csv": (b"1,2,3\n", "unknown file type"),
}


@pytest.mark.parametrize("name", sorted(BAD_INPUTS))
@pytest.mark.slow
def test_cli_reconstruct_rejects_bad_input_files_with_one_clear_line(trained, tmp_path, name):
    out, _ = trained
    content, message = BAD_INPUTS[name]
    path = tmp_path / name
    if name == "empty.npy":
        np.save(path, np.zeros((0, 3)))
    elif name == "shape.npy":
        np.save(path, np.zeros((10, 2)))
    elif name == "pic.png":
        Image.fromarray(np.zeros((32, 32, 3), np.uint8)).save(path)
    else:
        path.write_bytes(content)
    proc = run_cli("reconstruct", "--checkpoint", out / "checkpoint.pt", "--input", path, "--out", tmp_path / "o.ply")
    assert proc.returncode == 2, proc.stdout
    assert "Traceback" not in proc.stderr and name in proc.stderr and message in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o.ply").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--out", "x", "--set", "n_patchs=3"], "unknown config field 'n_patchs'"),
        (["train", "--out", "x", "--set", "n_patches=three"], "cannot read 'three' as int"),
        (["train", "--out", "x", "--set", "template=torus"], "template"),
        (["train", "--out", "x", "--data", "nowhere:/x"], "unknown source"),
        (["train", "--out", "x", "--data", "folder:/does/not/exist"], "is not a folder"),
        (["evaluate", "--checkpoint", "/does/not/exist.pt"], "no such checkpoint"),
    ],
)
def test_cli_reports_bad_options_clearly(args, message, tmp_path):
    proc = run_cli(*args, cwd=tmp_path)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


# evaluate with api.load_network replaced by one that raises ``error``: the CLI as a user runs it, otherwise
BROKEN_LOAD_MODEL = """import sys
import atlasnet_lib.api
from atlasnet_lib.checks import InputError

def broken(*args, **kwargs):
    raise {error}

atlasnet_lib.api.load_network = broken
from atlasnet_lib.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize(
    "error, code",
    [
        ("ValueError('operands could not be broadcast together')", 1),
        ("InputError('run.pt: operands could not be broadcast together')", 2),
    ],
)
def test_cli_reports_an_internal_value_error_with_its_traceback_and_only_bad_input_as_usage(tmp_path, error, code):
    script = BROKEN_LOAD_MODEL.format(error=error)
    proc = subprocess.run(
        [sys.executable, "-c", script, "evaluate", "--checkpoint", str(tmp_path / "run.pt")],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    assert proc.returncode == code, proc.stderr[-2000:]
    assert "operands could not be broadcast together" in proc.stderr
    if code == 1:  # a bug: Python's own report, with the stack that leads to it
        assert "Traceback" in proc.stderr and "in broken" in proc.stderr and "error:" not in proc.stderr
    else:  # the user's input: one line, no stack
        assert proc.stderr.strip().splitlines() == ["error: run.pt: operands could not be broadcast together"]
    # a bad option in the same program is still a usage error
    proc = subprocess.run(
        [sys.executable, "-c", script, "evaluate", "--checkpoint", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    assert proc.returncode == 2 and "is a folder, not a checkpoint file" in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_cli_training_killed_with_sigkill_resumes_and_matches_an_uninterrupted_run(mesh_folder, tmp_path):
    import signal
    import time

    args = [
        "-m",
        "atlasnet_lib",
        "train",
        "--data",
        f"folder:{mesh_folder}",
        "--quiet",
        *tiny_args(epochs=12, lr_steps=(8,)),
    ]
    ref = last_json(run_cli(*args[2:], "--out", tmp_path / "ref"))
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, *args, "--out", str(killed)], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 300
    while time.time() < deadline:
        history = killed / "history.json"
        if history.exists() and len(json.loads(history.read_text() or "[]")) >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = len(json.loads((killed / "history.json").read_text()))
    assert 3 <= done_before < 12, "the kill must land mid-training"
    resumed = last_json(run_cli(*args[2:], "--out", killed))
    history = json.loads((killed / "history.json").read_text())
    assert [r["epoch"] for r in history] == list(range(1, 13))  # no epoch lost or repeated
    ref_history = json.loads((tmp_path / "ref" / "history.json").read_text())
    assert [r["train_chamfer"] for r in history] == [r["train_chamfer"] for r in ref_history]
    assert resumed["test_chamfer"] == ref["test_chamfer"]


@pytest.mark.slow
def test_cli_reconstruct_with_poisson_gives_a_closed_mesh(trained, tmp_path):
    out, _ = trained
    src = tmp_path / "box.obj"
    trimesh.creation.box(extents=[2, 1, 1]).export(src)
    res = last_json(
        run_cli(
            "reconstruct",
            "--checkpoint",
            out / "checkpoint.pt",
            "--input",
            src,
            "--out",
            tmp_path / "psr.ply",
            "--method",
            "psr",
        )
    )
    mesh = trimesh.load(tmp_path / "psr.ply", force="mesh", process=False)
    assert res["method"] == "psr" and len(mesh.faces) == res["n_faces"] > 0
    assert mesh.is_watertight  # screened Poisson closes the open patches


def test_the_notebooks_command_builds_the_data_caches_before_any_kernel_starts(monkeypatch, tmp_path):
    import argparse

    import atlasnet_lib.data as data
    import atlasnet_lib.paper.notebook.sequence as sequence
    from atlasnet_lib.paper.cli import cmd_notebooks

    order = []
    monkeypatch.setattr(data, "ensure_caches", lambda: order.append("caches"))
    monkeypatch.setattr(sequence, "run_sequence", lambda *a, **k: order.append("notebooks") or {})
    args = argparse.Namespace(out=str(tmp_path), only="01,05", quick=False, timeout=60, jobs=2, threads=None)
    cmd_notebooks(args)
    assert order == ["caches", "notebooks"]  # two notebooks at once must not race to build a cache
