"""The main job's demo: fit AtlasNet patches directly to one real shape, write the mesh and a picture.

    python -m atlasnet_lib.paper demo --out out/demo

Paper section 3 in one run: K ReLU MLPs from the unit square, trained only by Chamfer distance to points of the
target, cover its surface; the regular grid of each square then carries over to a mesh at any resolution.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from ...data.paths import data_root
from ...files import atomic_write
from ...losses import chamfer_distance
from ...meshing import grid_mesh, patch_colors, save_mesh
from ...viz import draw_mesh, draw_points, frame
from ..fitting import FitConfig, fit_surface, target_points

DEFAULT_SHAPE = "airplane/quaternius_airplanes-commercial-airplane.glb"


def draw_demo_figure(
    target: np.ndarray, V: np.ndarray, F: np.ndarray, patch_ids: np.ndarray, losses: list[float], title: str, path: Path
) -> Path:
    """The demo's picture, written to ``path``: the target points and the fitted patches (same view, see
    :mod:`atlasnet_lib.viz`) beside the training curve."""
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(15, 5), dpi=110)
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    draw_points(ax, target, size=0.3)
    frame(ax, target, zoom=1.5, margin=1.05, title=f"target: {len(target)} surface points", fontsize=None)
    ax2 = fig.add_subplot(1, 3, 2, projection="3d")
    draw_mesh(ax2, V, F, patch_colors(patch_ids))
    frame(
        ax2,
        target,
        zoom=1.5,
        margin=1.05,
        fontsize=None,
        title=f"{patch_ids.max() + 1} fitted patches: {len(V)} vertices, {len(F)} triangles",
    )
    ax3 = fig.add_subplot(1, 3, 3)
    ax3.semilogy(losses)
    ax3.set_xlabel("step")
    ax3.set_ylabel("Chamfer distance (squared, mean both ways)")
    ax3.set_title("training curve")
    ax3.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp))
    finally:
        plt.close(fig)


def run_demo(
    out: str | Path,
    shape: str | Path | None = None,
    config: FitConfig | None = None,
    mesh_points: int = 22_500,
    n_target: int = 10_000,
    progress: bool = True,
) -> dict:
    """Fit, mesh, evaluate and draw. Returns (and writes as ``summary.json``) the figures of the run."""
    config = FitConfig() if config is None else config
    out = Path(out)
    shape_path = Path(shape) if shape is not None else data_root() / DEFAULT_SHAPE
    started = time.process_time()
    target = target_points(shape_path, n_target, config.seed)
    fitted = fit_surface(target, config, progress=progress)
    V, F, patch_ids = grid_mesh(fitted, config.template, config.n_patches, mesh_points)
    # Evaluation on regular grid samples (paper: "sampling points regularly on a grid ... yields better
    # performance") against fresh target points the fit never saw.
    fresh = target_points(shape_path, n_target, config.seed + 1)
    Vg, _, _ = grid_mesh(fitted, config.template, config.n_patches, 2500)
    cd = chamfer_distance(torch.from_numpy(Vg)[None], torch.from_numpy(fresh)[None]).loss.item()
    mesh_path = save_mesh(out / "fitted_patches.ply", V, F, patch_colors(patch_ids))
    png = draw_demo_figure(
        target,
        V,
        F,
        patch_ids,
        fitted.losses,
        f"{shape_path.name}: {config.n_patches} patches fitted by Chamfer distance "
        f"(CD x1e3 = {cd * 1e3:.2f} on 2500 grid points)",
        out / "fitted_patches.png",
    )
    summary = {
        "shape": str(shape_path),
        "config": asdict(config),
        "mesh": str(mesh_path),
        "figure": str(png),
        "n_vertices": int(len(V)),
        "n_faces": int(len(F)),
        "final_train_chamfer": fitted.losses[-1],
        "chamfer_x1e3_2500_grid_points": cd * 1e3,
        "cpu_seconds": time.process_time() - started,
    }
    atomic_write(out / "summary.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=2)))
    return summary
