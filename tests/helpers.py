"""What several test files use: ``Blobs`` (a toy dataset), ``MeshCopies`` (shapes in correspondence), ``tiny``
(the laptop preset at a size that trains in seconds) and ``tiny_args`` (a tiny training's ``--set`` options for the
command line). pytest puts this folder on the path of the tests it collects here, so a test file imports them with
``from helpers import Blobs, tiny``."""

import numpy as np
import torch

from atlasnet_lib.config import AtlasNetConfig, preset


class Blobs(torch.utils.data.Dataset):
    """Ellipsoid surfaces with random axes: a tiny dataset with points, normals and a fake image."""

    def __init__(self, n, seed, n_points=200):
        rng = np.random.default_rng(seed)
        self.axes = rng.uniform(0.3, 1.0, size=(n, 3))
        self.n_points, self.epoch = n_points, 0

    def set_epoch(self, epoch):
        self.epoch = epoch

    def __len__(self):
        return len(self.axes)

    def __getitem__(self, i):
        rng = np.random.default_rng([self.epoch, i])
        g = rng.normal(size=(self.n_points, 3))
        u = g / np.linalg.norm(g, axis=1, keepdims=True)
        p = u * self.axes[i]
        n = u / self.axes[i]
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        image = np.broadcast_to(self.axes[i][:, None, None], (3, 32, 32)).astype(np.float32)
        return {
            "points": torch.tensor(p, dtype=torch.float32),
            "normals": torch.tensor(n, dtype=torch.float32),
            "image": torch.from_numpy(image.copy()),
            "category": "blob",
            "name": f"b{i}",
        }


class MeshCopies:
    """Three moved copies of one mesh: vertex i corresponds across items (like anny's bodies). Item i's normalisation
    scale is ``0.8 + scale_step * i``."""

    def __init__(self, scale_step: float = 0.0):
        import trimesh

        sphere = trimesh.creation.icosphere(3)
        V = sphere.vertices * np.array([1.0, 0.6, 0.35])
        self.F = np.asarray(sphere.faces, np.int64)
        self.V = [V + s for s in (np.zeros(3), np.array([0.05, 0, 0]), np.array([0, -0.04, 0.02]))]
        self.scale_step = scale_step

    def __len__(self):
        return len(self.V)

    def correspondence_vertices(self, i):
        return self.V[i].astype(np.float32)

    def ground_truth_mesh(self, i):
        return self.V[i], self.F

    def normalization_of(self, i):
        return np.zeros(3), 0.8 + self.scale_step * i

    def __getitem__(self, i):
        return {"points": torch.from_numpy(self.V[i].astype(np.float32))}


# Asking for epochs and lr_steps turns the step-scheduled laptop preset into an epoch-length multistep run
# (AtlasNetConfig.replace): 4 epochs of the 2 or 3 batches of a Blobs set.
TINY = dict(
    n_patches=2,
    n_points=100,
    latent_dim=32,
    decoder_widths=(32, 16),
    encoder_widths=(16, 32),
    baseline_widths=(32, 32),
    batch_size=4,
    epochs=4,
    lr=1e-3,
    lr_steps=(3,),
    seed=0,
)


def tiny(**overrides) -> AtlasNetConfig:
    """The laptop preset at toy size, with ``overrides`` on top: ``tiny(epochs=2, model="points")``."""
    return preset("laptop", **{**TINY, **overrides})


# The command line's tiny training, on the five-meshes-a-category folders of tests/test_cli.py and conftest.py.
TINY_CLI = dict(
    n_patches=4,
    n_points=200,
    n_input_points=300,
    latent_dim=32,
    decoder_widths=(32, 16),
    encoder_widths=(16, 32),
    batch_size=4,
    epochs=3,
    lr_steps=(2,),
)


def tiny_args(**overrides) -> list[str]:
    """``["--set", "n_patches=4", ...]`` for ``python -m atlasnet_lib train``: TINY_CLI with ``overrides`` on top."""
    fields = {**TINY_CLI, **overrides}
    text = {name: ",".join(map(str, v)) if isinstance(v, tuple) else str(v) for name, v in fields.items()}
    return [arg for name, value in text.items() for arg in ("--set", f"{name}={value}")]


def load_benchmark(name: str):
    """The script ``benchmarks/<name>.py`` imported as a module (the benchmarks are scripts, not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"{name}_benchmark", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
