"""Fit K learnable parameterizations directly to one shape (paper section 3, eq. 1 with no shape feature).

Each patch is a ReLU MLP from the unit square to R^3; minimising the Chamfer distance between points sampled on
the patches and points of the target makes their union cover the surface. This is AtlasNet with the encoder
removed: one shape, no latent code -- the smallest experiment that shows the idea (used by the demo and the theory
notebook).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm.auto import tqdm

from .. import checks
from ..data import load_mesh, normalization_params, sample_surface
from ..losses import chamfer_distance
from ..models import PatchDecoder
from ..templates import template_samples

__all__ = ["FitConfig", "FittedAtlas", "fit_surface", "target_points"]


@dataclass(frozen=True)
class FitConfig:
    n_patches: int = 10
    template: str = "square"  # or "sphere" (then n_patches must be 1)
    widths: tuple[int, ...] = (128, 128, 128)
    n_points: int = 2500  # generated points per step, split over the patches
    steps: int = 1500
    lr: float = 1e-3
    lr_decay_at: float = 0.8  # fraction of the steps after which lr is divided by 10 (as the paper's schedule)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.template not in ("square", "sphere"):
            raise ValueError(f"FitConfig.template={self.template!r}: expected 'square' or 'sphere'")
        if self.template == "sphere" and self.n_patches != 1:
            raise ValueError(f"FitConfig: the sphere template has one patch, got n_patches={self.n_patches}")
        for name in ("n_patches", "n_points", "steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"FitConfig.{name} must be >= 1, got {getattr(self, name)}")


@dataclass
class FittedAtlas:
    decoder: PatchDecoder
    config: FitConfig
    losses: list[float] = field(default_factory=list)

    @torch.no_grad()
    def __call__(self, samples: torch.Tensor) -> torch.Tensor:
        """Template samples [1, K, P, d] (or [K, P, d]) -> surface points [1, K, P, 3]."""
        if samples.dim() == 3:
            samples = samples[None]
        self.decoder.eval()
        return self.decoder(samples, torch.zeros(samples.shape[0], 0, dtype=samples.dtype))


def fit_surface(
    target: torch.Tensor | np.ndarray, config: FitConfig = FitConfig(), progress: bool = True
) -> FittedAtlas:
    """Fit ``config.n_patches`` MLP patches to a target point cloud [N, 3] by minimising Chamfer distance."""
    target = torch.from_numpy(checks.points(target, "fit_surface: target points").astype(np.float32))
    torch.manual_seed(config.seed)
    d = 2 if config.template == "square" else 3
    # No shape feature: a zero-width latent, so the patches are plain MLPs of the template point (Prop. 1 setting:
    # ReLU and no batch-norm, hence piecewise affine).
    decoder = PatchDecoder(
        config.n_patches, d, 0, config.widths, "concat", batch_norm=False, activation="relu", output_activation="none"
    )
    opt = torch.optim.Adam(decoder.parameters(), lr=config.lr)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, [max(1, int(config.steps * config.lr_decay_at))], 0.1)
    gen = torch.Generator().manual_seed(config.seed)
    no_latent = torch.zeros(1, 0)
    result = FittedAtlas(decoder, config)
    bar = tqdm(range(config.steps), desc="fitting patches", disable=not progress, leave=False)
    for _ in bar:
        samples = template_samples(config.template, 1, config.n_patches, config.n_points, gen)
        points = decoder(samples, no_latent).reshape(1, -1, 3)
        loss = chamfer_distance(points, target[None]).loss.mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        result.losses.append(loss.item())
        bar.set_postfix(chamfer=f"{result.losses[-1]:.2e}", refresh=False)
    return result


def target_points(mesh_path, n_points: int, seed: int) -> np.ndarray:
    """A fitting target: ``n_points`` points sampled uniformly on the surface of the mesh file ``mesh_path``,
    normalised to the unit ball (the official UnitBall), float32 [n_points, 3]."""
    mesh = load_mesh(mesh_path)  # one InputError naming the file and the problem
    points, _ = sample_surface(mesh.V, mesh.F, n_points, np.random.default_rng(seed))
    center, scale = normalization_params(points, "UnitBall")
    return ((points - center) / scale).astype(np.float32)
