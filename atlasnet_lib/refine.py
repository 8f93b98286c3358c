"""Test-time refinement (3D-CODED, Groueix et al. ECCV 2018, section 3.3): fit a trained network to one shape.

A feed-forward AtlasNet maps a shape to a latent code in one pass, and a network trained on ~100 shapes maps a shape
it never saw to a code that is only roughly right. The code is a free variable of the decoder, though: starting from
the encoder's guess, gradient descent on the Chamfer distance between the decoded surface and the input points
finds a code that fits this shape (``what="latent"``); letting a *copy* of the decoder move too fits details the
latent space cannot express (``what="latent+decoder"``, with a smaller learning rate so the copy stays near the
trained decoder and keeps its parameterisation -- patches stay where the atlas put them, which is what makes
correspondences through the template meaningful).

The shipped network is never changed: the decoder is deep-copied before it is optimised, and the model passed in
keeps its mode, weights and buffers. Every step draws fresh random template samples (as training does), so the
surface is fitted, not ``n_points`` fixed points; the loss, the Chamfer and every reported figure are float32 --
only the networks run under the model's precision (bf16 autocast for ``precision="bf16"``).

    refined = refine(model, points)                      # points: [N, 3] in the network's normalised frame
    refined.losses                                       # Chamfer to the input per step
    V, F, patch = refined.mesh(10_000)                   # the refined surface, meshed on the template grid
"""

from __future__ import annotations

import contextlib
import copy
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm.auto import tqdm

from .losses import chamfer_distance
from .meshing import grid_mesh
from .models import AtlasNet, PointsBaseline

__all__ = ["RefineConfig", "Refined", "refine"]

WHAT = ("latent", "latent+decoder")


@dataclass(frozen=True)
class RefineConfig:
    steps: int = 200
    what: str = "latent"  # "latent", or "latent+decoder" (a copy of the decoder is optimised too)
    lr: float = 1e-2  # Adam on the latent code
    decoder_lr: float = 1e-4  # Adam on the decoder copy: small, so the copy stays near the trained decoder
    n_points: int = 2500  # generated points per step (fresh random template samples every step)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.what not in WHAT:
            raise ValueError(f"RefineConfig.what={self.what!r}: expected one of {WHAT}")
        if self.steps < 0:
            raise ValueError(f"RefineConfig.steps must be >= 0, got {self.steps}")
        if self.n_points < 1:
            raise ValueError(f"RefineConfig.n_points must be >= 1, got {self.n_points}")
        for name in ("lr", "decoder_lr"):
            if not getattr(self, name) > 0:
                raise ValueError(f"RefineConfig.{name} must be > 0, got {getattr(self, name)}")


@dataclass
class Refined:
    """One shape's refined code and the decoder that reads it (a refined copy, or the model's own)."""

    model: torch.nn.Module  # decodes ``latent``; a copy of the passed model when the decoder was refined
    latent: torch.Tensor  # [1, L]
    config: RefineConfig
    losses: list[float] = field(default_factory=list)  # Chamfer to the input points, before each step
    seconds: float = 0.0  # the refinement loop's wall time (held-out measurements excluded)
    held_out: list[tuple[int, float]] = field(default_factory=list)  # (step, Chamfer of points() to held-out points)

    @torch.no_grad()
    def decode(self, samples: torch.Tensor | None = None) -> torch.Tensor:
        """Template samples [1, K, P, d] -> points [1, K, P, 3] (AtlasNet); the Points baseline's [1, N, 3|6]."""
        device = self.latent.device
        with _evaluating(self.model), _precision(self.model, device):
            if isinstance(self.model, PointsBaseline):
                return self.model.decode(self.latent).float()
            return self.model.decode(self.latent, samples.to(device)).float()

    @torch.no_grad()
    def points(self, n_points: int | None = None) -> torch.Tensor:
        """The refined surface sampled on the template's regular grid: [N, 3] (the Points baseline: its output)."""
        if isinstance(self.model, PointsBaseline):
            return self.decode()[0]
        grid, _ = self.model.template_grid(n_points)
        return self.decode(torch.from_numpy(grid)[None]).reshape(-1, 3)

    def mesh(self, n_points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """V, F, patch id per vertex of the refined surface (``meshing.grid_mesh`` on the template grid)."""
        if isinstance(self.model, PointsBaseline):
            raise ValueError("the Points baseline generates a point cloud, not a surface: use points()")
        tm = self.model.template_mesh
        cfg = self.model.cfg
        return grid_mesh(self.decode, cfg.template, cfg.n_patches, n_points,
                         mesh=None if tm is None else (tm[0].cpu().numpy(), tm[1].cpu().numpy()))


def _precision(model: torch.nn.Module, device: torch.device):
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=model.cfg.precision == "bf16")


@contextlib.contextmanager
def _evaluating(model: torch.nn.Module):
    """Eval mode for the block (batch-norm reads its running statistics, never updates them), then the caller's."""
    was_training = model.training
    model.eval()
    try:
        yield model
    finally:
        model.train(was_training)


def _check_points(points, model: torch.nn.Module) -> torch.Tensor:
    device = next(model.parameters()).device
    points = torch.as_tensor(np.asarray(points.detach().cpu() if isinstance(points, torch.Tensor) else points,
                                        dtype=np.float32)).to(device)
    if points.dim() == 3 and points.shape[0] == 1:
        points = points[0]
    if points.dim() != 2 or points.shape[1] != 3 or len(points) < 1:
        raise ValueError(f"refine expects target points [N, 3] (or [1, N, 3]), got shape {tuple(points.shape)}")
    if not torch.isfinite(points).all():
        raise ValueError(f"refine: {int((~torch.isfinite(points).all(1)).sum())} target points have NaN or Inf")
    return points


def refine(model: torch.nn.Module, points, config: RefineConfig = RefineConfig(), latent: torch.Tensor | None = None,
           progress: bool | None = None, held_out=None, held_out_every: int = 25) -> Refined:
    """Refine ``model``'s code for the shape ``points`` [N, 3] (normalised as the encoder's inputs) by Adam on the
    Chamfer distance to ``points``.

    ``latent``: the starting code [1, L]; by default the encoder's code of ``points`` (a single-view network has
    no point encoder: pass ``model.encoder(image)``). ``progress``: a tqdm bar (default: only in an interactive
    session). Deterministic on CPU for a given ``config.seed``; runs on the model's device.

    ``held_out``: other points of the same shape [M, 3]; every ``held_out_every`` steps (and at the end) the Chamfer
    of the regular-grid surface (:meth:`Refined.points`) to them is recorded in ``held_out`` -- the honest curve,
    since the loss itself is measured on the points being fitted.
    """
    if not isinstance(model, (AtlasNet, PointsBaseline)):
        raise TypeError(f"refine expects an AtlasNet or PointsBaseline model, got {type(model).__name__}")
    if isinstance(model, PointsBaseline) and model.cfg.predict_normals:
        raise ValueError("refine fits positions by Chamfer; the Points baseline + normals would need its 6-D target")
    target = _check_points(points, model)
    device = target.device
    check = None if held_out is None else _check_points(held_out, model)[None]
    if held_out_every < 1:
        raise ValueError(f"refine: held_out_every must be >= 1, got {held_out_every}")
    with torch.no_grad(), _evaluating(model), _precision(model, device):
        if latent is None:
            if model.cfg.encoder != "pointnet":
                raise ValueError("a single-view network encodes images: pass latent=model.encoder(image)")
            idx = torch.randperm(len(target), generator=torch.Generator().manual_seed(config.seed))
            latent = model.encoder(target[idx[:model.cfg.n_input_points].to(device)][None])
    start = latent.detach().float().clone().to(device)
    if start.shape != (1, model.cfg.latent_dim):
        raise ValueError(f"refine: latent must be [1, {model.cfg.latent_dim}], got {tuple(start.shape)}")

    refine_decoder = config.what == "latent+decoder"
    net = copy.deepcopy(model) if refine_decoder else model
    decoder = net.decoder if isinstance(net, AtlasNet) else torch.nn.ModuleList([*net.fcs, *net.bns, net.out])
    code = torch.nn.Parameter(start)
    groups = [{"params": [code], "lr": config.lr}]
    if refine_decoder:
        groups.append({"params": [p for p in decoder.parameters() if p.is_floating_point()],
                       "lr": config.decoder_lr})
    opt = torch.optim.Adam(groups)
    gen = torch.Generator().manual_seed(config.seed)
    result = Refined(net, code.data, config)
    if progress is None:
        progress = _interactive()
    flags = [p.requires_grad for p in decoder.parameters()]
    started, measuring = time.perf_counter(), 0.0

    def measure(step: int) -> None:
        nonlocal measuring
        t = time.perf_counter()
        result.latent = code.detach()
        result.held_out.append((step, chamfer_distance(result.points()[None], check)
                                .loss.item()))
        measuring += time.perf_counter() - t

    # eval: batch-norm (if any) keeps its running statistics -- one shape is no batch
    with _evaluating(net):
        try:
            for p in decoder.parameters():
                p.requires_grad_(refine_decoder)  # the shipped decoder accumulates no gradient
            bar = tqdm(range(config.steps + 1), desc=f"refining ({config.what})", disable=not progress, leave=False)
            for step in bar:
                with _precision(net, device):
                    if isinstance(net, AtlasNet):
                        pred = net.decode(code, net.sample_template(1, config.n_points, gen)).reshape(1, -1, 3)
                    else:
                        pred = net.decode(code)
                loss = chamfer_distance(pred.float(), target[None]).loss.mean()
                result.losses.append(loss.item())
                if check is not None and (step % held_out_every == 0 or step == config.steps):
                    measure(step)
                if step == config.steps:  # the last entry is the loss of the final code: no step after it
                    break
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                bar.set_postfix(chamfer=f"{result.losses[-1]:.2e}", refresh=False)
        finally:
            for p, flag in zip(decoder.parameters(), flags):
                p.requires_grad_(flag)
    result.latent = code.detach()
    result.seconds = time.perf_counter() - started - measuring
    return result


def _interactive() -> bool:
    import sys

    return hasattr(sys, "ps1") or "ipykernel" in sys.modules
