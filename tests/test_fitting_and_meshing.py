"""Direct patch fitting (paper section 3), grid meshing, mesh export, and the demo / CLI main job."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from atlasnet_lib.losses import chamfer_distance
from atlasnet_lib.meshing import grid_mesh, patch_colors, save_mesh
from atlasnet_lib.paper.fitting import FitConfig, fit_surface

REPO = Path(__file__).resolve().parents[1]


def _sphere_points(n, seed=0):
    g = np.random.default_rng(seed).normal(size=(n, 3))
    return (g / np.linalg.norm(g, axis=1, keepdims=True) * 0.8).astype(np.float32)


def test_fitting_patches_reduces_chamfer_to_a_sphere_and_is_seed_deterministic():
    target = _sphere_points(2000)
    cfg = FitConfig(n_patches=4, widths=(64, 64), n_points=400, steps=200, lr=5e-3, seed=1)
    a = fit_surface(target, cfg, progress=False)
    b = fit_surface(target, cfg, progress=False)
    assert a.losses == b.losses  # same seed, same numbers
    assert a.losses[-1] < 0.02 * a.losses[0]
    V, F, _ = grid_mesh(a, "square", 4, 400)
    cd = chamfer_distance(torch.from_numpy(V)[None], torch.from_numpy(target)[None]).loss.item()
    assert cd < 0.01  # squared distances: the patches lie within ~0.07 of the sphere of radius 0.8


def test_fit_surface_rejects_bad_targets():
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        fit_surface(np.zeros((10, 2)), FitConfig(steps=1), progress=False)
    with pytest.raises(ValueError, match="NaN or Inf"):
        fit_surface(np.full((10, 3), np.nan), FitConfig(steps=1), progress=False)
    with pytest.raises(ValueError, match="one patch"):
        FitConfig(template="sphere", n_patches=3)


def test_grid_mesh_is_the_same_in_any_chunking_and_keeps_patch_topology():
    fitted = fit_surface(_sphere_points(500), FitConfig(n_patches=3, widths=(16,), steps=2), progress=False)
    V1, F1, ids1 = grid_mesh(fitted, "square", 3, 3 * 900, chunk=10**9)
    V2, F2, ids2 = grid_mesh(fitted, "square", 3, 3 * 900, chunk=7)
    assert np.allclose(V1, V2, atol=1e-6) and np.array_equal(F1, F2) and np.array_equal(ids1, ids2)
    assert V1.shape == (2700, 3) and F1.shape == (3 * 2 * 29 * 29, 3)
    assert (ids1[F1] == ids1[F1][:, :1]).all()  # no triangle straddles two patches


def test_grid_mesh_on_sphere_template_is_closed():
    fitted = fit_surface(
        _sphere_points(500), FitConfig(n_patches=1, template="sphere", widths=(16,), steps=2), progress=False
    )
    V, F, _ = grid_mesh(fitted, "sphere", 1, 1000)
    mesh = trimesh.Trimesh(V, F, process=False)
    assert len(V) >= 1000
    edges = np.sort(mesh.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".glb"])
def test_save_mesh_writes_atomically_with_patch_colours(tmp_path, suffix):
    V, F = trimesh.creation.box().vertices, trimesh.creation.box().faces
    ids = np.arange(len(V)) % 3
    path = save_mesh(tmp_path / f"m{suffix}", V, F, patch_colors(ids))
    assert [p.name for p in tmp_path.iterdir()] == [f"m{suffix}"]  # no temp file left behind
    back = trimesh.load(path, force="mesh", process=False)
    assert len(back.faces) == len(F)
    if suffix == ".ply":
        assert np.array_equal(back.visual.vertex_colors, patch_colors(ids))


@pytest.mark.slow
def test_demo_cli_writes_mesh_png_and_summary(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "atlasnet_lib.paper",
            "demo",
            "--out",
            str(out),
            "--steps",
            "40",
            "--patches",
            "4",
            "--mesh-points",
            "1000",
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["n_vertices"] >= 1000 and summary["chamfer_x1e3_2500_grid_points"] > 0
    mesh = trimesh.load(out / "fitted_patches.ply", force="mesh", process=False)
    assert len(mesh.vertices) == summary["n_vertices"]
    png = (out / "fitted_patches.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert json.loads((out / "summary.json").read_text()) == summary


def test_demo_cli_reports_missing_shape_file_clearly(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "atlasnet_lib.paper",
            "demo",
            "--out",
            str(tmp_path / "x"),
            "--shape",
            str(tmp_path / "nope.glb"),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert proc.returncode == 2
    assert "nope.glb" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x").exists()


def test_demo_cli_rejects_non_mesh_file(tmp_path):
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"\x00\x01garbage" * 10)
    proc = subprocess.run(
        [sys.executable, "-m", "atlasnet_lib.paper", "demo", "--out", str(tmp_path / "x"), "--shape", str(bad)],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert proc.returncode == 2
    assert "bad.ply" in proc.stderr and "Traceback" not in proc.stderr
