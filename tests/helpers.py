"""What several test files train on: ``Blobs`` (a toy dataset), ``tiny`` (the laptop preset at a size that trains
in seconds) and ``tiny_args`` (a tiny training's ``--set`` options for the command line). pytest puts this folder
on the path of the tests it collects here, so a test file imports them with ``from helpers import Blobs, tiny``."""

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
        return {"points": torch.tensor(p, dtype=torch.float32), "normals": torch.tensor(n, dtype=torch.float32),
                "image": torch.from_numpy(image.copy()), "category": "blob", "name": f"b{i}"}


# Asking for epochs and lr_steps turns the step-scheduled laptop preset into an epoch-length multistep run
# (AtlasNetConfig.replace): 4 epochs of the 2 or 3 batches of a Blobs set.
TINY = dict(n_patches=2, n_points=100, latent_dim=32, decoder_widths=(32, 16), encoder_widths=(16, 32),
            baseline_widths=(32, 32), batch_size=4, epochs=4, lr=1e-3, lr_steps=(3,), seed=0)


def tiny(**overrides) -> AtlasNetConfig:
    """The laptop preset at toy size, with ``overrides`` on top: ``tiny(epochs=2, model="points")``."""
    return preset("laptop", **{**TINY, **overrides})


# The command line's tiny training, on the five-meshes-a-category folders of tests/test_cli.py and conftest.py.
TINY_CLI = dict(n_patches=4, n_points=200, n_input_points=300, latent_dim=32, decoder_widths=(32, 16),
                encoder_widths=(16, 32), batch_size=4, epochs=3, lr_steps=(2,))


def tiny_args(**overrides) -> list[str]:
    """``["--set", "n_patches=4", ...]`` for ``python -m atlasnet_lib train``: TINY_CLI with ``overrides`` on top."""
    fields = {**TINY_CLI, **overrides}
    text = {name: ",".join(map(str, v)) if isinstance(v, tuple) else str(v) for name, v in fields.items()}
    return [arg for name, value in text.items() for arg in ("--set", f"{name}={value}")]
