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
only the networks run at the model's precision (bf16 autocast where :mod:`atlasnet_lib.precision` resolves
``model.precision`` to "bf16").

    refined = refine(model, points)                      # points: [N, 3] in the network's normalised frame
    refined.losses                                       # Chamfer to the input per step
    mesh = refined.mesh(10_000)                          # the refined surface, meshed on the template grid

Single view has no points to fit, but a render carries two more things: the object's silhouette (its alpha
channel) and the camera it was taken with (``rendering_metadata.txt``). :func:`refine_to_silhouette` moves the
single-view network's code until the decoded surface, seen through that camera, covers the silhouette and stays
inside it (a 2-D Chamfer distance between the projected points and the silhouette's pixels). Only the code moves:
one view says nothing about depth, and the decoder's latent space is what keeps the surface a plausible shape.

    refined = refine_to_silhouette(model, rgba, view)    # rgba: uint8 [H, W, 4]; view: (azimuth, elevation, ...)
"""

from __future__ import annotations

import contextlib
import copy
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch.func import functional_call, stack_module_state, vmap
from tqdm.auto import tqdm

from . import checks
from .data.formats import composite_on_white
from .losses import chamfer_distance
from .models import AtlasMesh, autocast, check_network, evaluating
from .viz.camera import DISTANCE, FOV_DEGREES, project

__all__ = [
    "RefineConfig",
    "Refined",
    "refine",
    "refine_many",
    "render_frame",
    "silhouette",
    "image_code",
    "refine_to_silhouette",
]

WHAT = ("latent", "latent+decoder")


@dataclass(frozen=True)
class RefineConfig:
    """What a test-time refinement optimises, and how long: the settings of :func:`refine` and its variants.

    ``steps`` Adam steps (0: only the starting loss is measured), on the code alone (``what="latent"``) or on the
    code and a copy of the decoder (``"latent+decoder"``), each step on ``n_points`` fresh random template samples
    drawn from ``seed``. Invalid values raise ``ValueError`` at construction.
    """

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
        """The refined shape's points [1, N, 3 or 6]: at template ``samples`` [1, K, P, d] for a surface (default:
        the regular grid), a point cloud's own points."""
        device = self.latent.device
        with evaluating(self.model), autocast(self.model, device):
            if samples is None:
                return self.model.grid_points(self.latent).float()
            return self.model.points_at(self.latent, samples.to(device)).float()

    @torch.no_grad()
    def points(self, n_points: int | None = None) -> torch.Tensor:
        """The refined shape on the template's regular grid: [N, 3 or 6] (a point cloud: its points)."""
        with evaluating(self.model), autocast(self.model, self.latent.device):
            return self.model.grid_points(self.latent, n_points)[0].float()

    def mesh(self, n_points: int) -> AtlasMesh:
        """The refined surface meshed on the template grid (:meth:`AtlasNet.generate_mesh`, so in float32)."""
        with evaluating(self.model):
            return self.model.generate_mesh(self.latent, n_points)


@contextlib.contextmanager
def _trainable(module: torch.nn.Module, flag: bool):
    """The block with every parameter of ``module`` set to require gradients or not (``flag``), then each as it
    was -- so a refinement never leaves the shipped decoder accumulating gradients, nor unfreezes it."""
    params = list(module.parameters())
    flags = [p.requires_grad for p in params]
    try:
        for p in params:
            p.requires_grad_(flag)
        yield module
    finally:
        for p, was in zip(params, flags):
            p.requires_grad_(was)


def _check_points(points, model: torch.nn.Module) -> torch.Tensor:
    device = next(model.parameters()).device
    if getattr(points, "ndim", None) == 3 and len(points) == 1:  # a batch of one shape, as the encoder takes
        points = points[0]
    points = checks.points(points, "refine: target points")
    return torch.from_numpy(points.astype(np.float32)).to(device)


def _encoder_code(model: torch.nn.Module, target: torch.Tensor, config: RefineConfig, hint: str) -> torch.Tensor:
    """The starting code [1, L]: the encoder's code of ``n_input_points`` of ``target`` drawn with ``config.seed``
    (the same draw for :func:`refine` and :func:`refine_many`, so both start from the same code)."""
    if model.reads_images:
        raise ValueError(f"a single-view network encodes images: pass {hint}")
    idx = torch.randperm(len(target), generator=torch.Generator().manual_seed(config.seed))
    # float32, as model.encode: the feed-forward code a refinement starts from is the one reported beside it
    with torch.no_grad(), evaluating(model):
        return model.encoder(target[idx[: model.cfg.n_input_points].to(target.device)][None])


def _descend(
    opt: torch.optim.Optimizer, loss_of, steps: int, desc: str, progress: bool, after=None
) -> list[list[float]]:
    """The Adam loop every refinement shares. ``loss_of(step)`` gives the per-shape losses [S] of the current
    parameters; they are recorded (one list per step), ``after(step)`` runs (e.g. a held-out measurement), and
    unless this was the last of the ``steps + 1`` evaluations one step is taken on their sum -- whose gradient with
    respect to one shape's parameters is that shape's own. The last record is the loss of the final parameters."""
    history = []
    bar = tqdm(range(steps + 1), desc=desc, disable=not progress, leave=False)
    for step in bar:
        loss = loss_of(step)
        history.append(loss.tolist())
        if after is not None:
            after(step)
        if step == steps:
            break
        opt.zero_grad(set_to_none=True)
        loss.sum().backward()
        opt.step()
        bar.set_postfix(loss=f"{history[-1][0]:.2e}", refresh=False)
    return history


def _refine_inputs(model, points, config: RefineConfig, latent, held_out, held_out_every: int):
    """:func:`refine`'s inputs checked: (target [N, 3], held-out points [1, M, 3] or None, starting code [1, L])."""
    check_network(model, "refine")
    if model.has_normals:
        raise ValueError("refine fits positions by Chamfer; a network that predicts normals would need a 6-D target")
    target = _check_points(points, model)
    check = None if held_out is None else _check_points(held_out, model)[None]
    if held_out_every < 1:
        raise ValueError(f"refine: held_out_every must be >= 1, got {held_out_every}")
    if latent is None:
        latent = _encoder_code(model, target, config, "latent=model.encoder(image)")
    start = latent.detach().float().clone().to(target.device)
    if start.shape != (1, model.cfg.latent_dim):
        raise ValueError(f"refine: latent must be [1, {model.cfg.latent_dim}], got {tuple(start.shape)}")
    return target, check, start


def refine(
    model: torch.nn.Module,
    points,
    config: RefineConfig = RefineConfig(),
    latent: torch.Tensor | None = None,
    progress: bool | None = None,
    held_out=None,
    held_out_every: int = 25,
) -> Refined:
    """Refine ``model``'s code for one shape by Adam on the Chamfer distance to its points; returns a :class:`Refined`.

    Args:
        model: a trained network (any mode: it is run in eval mode and left as it was); never changed, a decoder
            refined with ``what="latent+decoder"`` is a deep copy.
        points: the shape, a float tensor or array [N, 3] (or [1, N, 3]), in the network's normalised frame (as
            the encoder's inputs: unit ball, centroid at the origin).
        config: a :class:`RefineConfig`: steps, what moves, learning rates, points per step, seed.
        latent: the starting code [1, L]; by default the encoder's code of ``model.cfg.n_input_points`` of
            ``points`` drawn with ``config.seed`` (a single-view network has no point encoder: pass
            ``model.encoder(image)``).
        progress: a tqdm bar; None: only when run interactively.
        held_out: other points of the same shape [M, 3], in the same frame. Every ``held_out_every`` steps (and at
            the end) the Chamfer of the regular-grid surface (:meth:`Refined.points`) to them is recorded in
            ``Refined.held_out`` -- the honest curve, since the loss itself is measured on the points being fitted.
        held_out_every: steps between two held-out measurements.

    Returns:
        A :class:`Refined`: the code and the network that decodes it, ``losses`` (float32 Chamfer to ``points``
        before each step, ``config.steps + 1`` values, the last one of the final code), ``held_out`` and
        ``seconds`` (the loop's wall time, held-out measurements excluded).

    Deterministic on CPU for a given ``config.seed``; runs on the model's device.
    """
    target, check, start = _refine_inputs(model, points, config, latent, held_out, held_out_every)
    device = target.device
    refine_decoder = config.what == "latent+decoder"
    net = copy.deepcopy(model) if refine_decoder else model
    decoder = net.code_reader()
    code = torch.nn.Parameter(start)
    groups = [{"params": [code], "lr": config.lr}]
    if refine_decoder:
        groups.append({"params": [p for p in decoder.parameters() if p.is_floating_point()], "lr": config.decoder_lr})
    opt = torch.optim.Adam(groups)
    gen = torch.Generator().manual_seed(config.seed)
    result = Refined(net, code.data, config)
    if progress is None:
        progress = _interactive()
    started, measuring = time.perf_counter(), 0.0

    def measure(step: int) -> None:
        nonlocal measuring
        t = time.perf_counter()
        result.latent = code.detach()
        result.held_out.append((step, chamfer_distance(result.points()[None], check).loss.item()))
        measuring += time.perf_counter() - t

    def loss_of(step: int) -> torch.Tensor:
        with autocast(net, device):
            pred = net.sample(code, config.n_points, gen)
        return chamfer_distance(pred.float(), target[None]).loss

    def after(step: int) -> None:
        if check is not None and (step % held_out_every == 0 or step == config.steps):
            measure(step)

    # eval: batch-norm (if any) keeps its running statistics -- one shape is no batch
    # the shipped decoder accumulates no gradient (a refined copy does)
    with evaluating(net), _trainable(decoder, refine_decoder):
        history = _descend(opt, loss_of, config.steps, f"refining ({config.what})", progress, after)
    result.losses = [h[0] for h in history]
    result.latent = code.detach()
    result.seconds = time.perf_counter() - started - measuring
    return result


def refine_many(
    model: torch.nn.Module,
    shapes,
    config: RefineConfig = RefineConfig(),
    latents=None,
    progress: bool | None = None,
    chunk: int = 16,
) -> list[Refined]:
    """:func:`refine` for many shapes at once: ``shapes`` is [S, N, 3] (or a list of [N_i, 3] arrays), the result
    one :class:`Refined` per shape, in order.

    Each shape is refined as :func:`refine` would refine it alone -- its own code, its own decoder copy for
    ``"latent+decoder"``, its own template draws from ``config.seed`` -- but ``chunk`` shapes share every network
    call: the codes are one [chunk, L] tensor, the decoder copies one stack of weights evaluated with
    ``torch.func.vmap``, and the loss is the sum of the per-shape Chamfer distances, whose gradient with respect to
    one shape's code or decoder copy is that shape's own. Adam acts element-wise, so the result equals the
    one-by-one refinement up to floating-point summation order (tests/test_refine.py checks it; under bf16 autocast
    the rounding differs more, the fits are equally good). Batching saves the per-call overhead of many small
    network calls: it pays for ``"latent"``, less for ``"latent+decoder"``, where the per-point work dominates
    (``benchmarks/refine.py batched`` measures both).

    Args:
        model: a trained network, as for :func:`refine` (a single-view one needs ``latents``).
        shapes: a float tensor or array [S, N, 3], or a list of S arrays [N_i, 3], in the network's normalised
            frame. Shapes with different point counts are batched by count.
        config: a :class:`RefineConfig`, the same for every shape.
        latents: the starting codes [S, L]; by default each shape's encoder code, as :func:`refine` draws it.
        progress: a tqdm bar over the shapes; None: only when run interactively.
        chunk: at most this many shapes share one batched refinement.

    Returns:
        S :class:`Refined`, in the order of ``shapes``. ``seconds`` of each is its chunk's wall time divided among
        the chunk's shapes; there are no held-out measurements.

    The Points baseline has no template to vmap over: its shapes are refined one by one (same results).
    """
    check_network(model, "refine_many")
    if chunk < 1:
        raise ValueError(f"refine_many: chunk must be >= 1, got {chunk}")
    targets = [
        _check_points(s, model)
        for s in (shapes if not isinstance(shapes, (np.ndarray, torch.Tensor)) or shapes.ndim == 3 else [shapes])
    ]
    if latents is not None:
        latents = torch.as_tensor(latents).detach().float()
        if latents.shape != (len(targets), model.cfg.latent_dim):
            raise ValueError(
                f"refine_many: latents must be [{len(targets)}, {model.cfg.latent_dim}] (one code per "
                f"shape), got {tuple(latents.shape)}"
            )
    if progress is None:
        progress = _interactive()
    starts = [None if latents is None else latents[i : i + 1] for i in range(len(targets))]
    if not model.has_surface:
        return [refine(model, t, config, latent=z, progress=progress) for t, z in zip(targets, starts)]
    results: list[Refined | None] = [None] * len(targets)
    by_count: dict[int, list[int]] = {}
    for i, t in enumerate(targets):
        by_count.setdefault(len(t), []).append(i)
    groups = [idx[s : s + chunk] for idx in by_count.values() for s in range(0, len(idx), chunk)]
    bar = tqdm(
        total=len(targets), desc=f"refining {len(targets)} shapes ({config.what})", disable=not progress, leave=False
    )
    for idx in groups:
        for i, r in zip(idx, _refine_batch(model, [targets[i] for i in idx], config, [starts[i] for i in idx])):
            results[i] = r
        bar.update(len(idx))
    bar.close()
    return results


def _refine_batch(
    model: torch.nn.Module, targets: list[torch.Tensor], config: RefineConfig, starts: list[torch.Tensor | None]
) -> list[Refined]:
    """One vmapped refinement of len(targets) shapes with equal point counts (see :func:`refine_many`)."""
    device = targets[0].device
    S = len(targets)
    target = torch.stack(targets)  # [S, N, 3]
    codes = [
        _encoder_code(model, t, config, "latents=model.encoder(images)") if z is None else z.to(device)
        for t, z in zip(targets, starts)
    ]
    code = torch.nn.Parameter(torch.cat(codes).float().clone())
    refine_decoder = config.what == "latent+decoder"
    decoder = model.code_reader()
    groups = [{"params": [code], "lr": config.lr}]
    if refine_decoder:
        params, buffers = stack_module_state([decoder] * S)  # [S, ...] copies of every weight
        params = {k: v.detach().clone().requires_grad_(v.is_floating_point()) for k, v in params.items()}
        groups.append({"params": [p for p in params.values() if p.requires_grad], "lr": config.decoder_lr})

        def one(p, b, z, s):  # one shape through its own decoder copy
            return functional_call(decoder, (p, b), (s[None], z[None]))[0]

        decode = vmap(one)
    opt = torch.optim.Adam(groups)
    gens = [torch.Generator().manual_seed(config.seed) for _ in range(S)]  # refine()'s draws, per shape
    started = time.perf_counter()

    def loss_of(step: int) -> torch.Tensor:  # [S]
        samples = torch.cat([model.template_samples(1, config.n_points, False, g) for g in gens])
        with autocast(model, device):
            pred = decode(params, buffers, code, samples) if refine_decoder else model.decode(code, samples)
        return chamfer_distance(pred.reshape(S, -1, 3).float(), target).loss

    # gradients go to the copies (or the codes), never to the shipped decoder
    with evaluating(model), _trainable(decoder, False):
        history = _descend(opt, loss_of, config.steps, "", False)
    losses = [list(shape) for shape in zip(*history)]
    seconds = (time.perf_counter() - started) / S
    out = []
    for s in range(S):
        net = model
        if refine_decoder:
            net = copy.deepcopy(model)
            with torch.no_grad():
                for name, p in net.decoder.named_parameters():
                    p.copy_(params[name][s])
        out.append(Refined(net, code.detach()[s : s + 1].clone(), config, losses[s], seconds))
    return out


# --- single view: the code refined to the input's silhouette ---------------------------------------------------------


def render_frame(points: torch.Tensor) -> torch.Tensor:
    """``points`` [..., N, 3] placed as the renders place a shape (:func:`atlasnet_lib.viz.raycast.unit_ball`:
    bounding-box centre at the origin, farthest point at distance 1), computed from the points themselves -- the
    network's frame (centroid, unit ball) differs from the render's by a shape-dependent shift and scale, and no
    ground truth is there at test time to say which."""
    hi, lo = points.max(-2, keepdim=True).values, points.min(-2, keepdim=True).values
    centered = points - (hi + lo) / 2
    return centered / centered.norm(dim=-1, keepdim=True).amax(-2, keepdim=True).clamp_min(1e-12)


def silhouette(rgba, threshold: float = 0.5) -> np.ndarray:
    """The object's pixels of an RGBA render [H, W, 4] (uint8, or floats in [0, 1]): the centres of the pixels whose
    alpha exceeds ``threshold``, as [M, 2] image coordinates of :func:`project`. An image without an alpha channel,
    or one whose alpha marks nothing or everything, has no silhouette to fit: ``InputError``."""
    rgba = np.asarray(rgba)
    if rgba.ndim != 3 or rgba.shape[2] != 4 or rgba.shape[0] != rgba.shape[1]:
        raise checks.InputError(
            f"silhouette: expected a square RGBA image [H, H, 4] (the alpha channel marks the "
            f"object), got shape {list(rgba.shape)}"
        )
    alpha = rgba[..., 3] / 255.0 if np.issubdtype(rgba.dtype, np.integer) else rgba[..., 3].astype(np.float64)
    rows, cols = np.nonzero(alpha > threshold)
    if len(rows) == 0 or len(rows) == alpha.size:
        raise checks.InputError(
            f"silhouette: the alpha channel marks {'no' if len(rows) == 0 else 'every'} pixel "
            "as the object: there is no silhouette to fit (a render with a transparent "
            "background is needed)"
        )
    size = alpha.shape[0]
    return np.stack([(cols + 0.5) / size * 2 - 1, 1 - (rows + 0.5) / size * 2], 1).astype(np.float32)


def _check_single_view(model, who: str) -> None:
    if not check_network(model, who).reads_images:
        raise TypeError(f"{who} expects a single-view network (one that reads images), got {model.kind}")


def image_code(model: torch.nn.Module, rgba) -> torch.Tensor:
    """A single-view network's code [1, L] of the render ``rgba`` (uint8 [H, W, 4]), composited on white and resized
    as the training images were (:meth:`ShapeNetwork.batch_inputs`)."""
    _check_single_view(model, "image_code")
    device = next(model.parameters()).device
    image = torch.from_numpy(composite_on_white(np.asarray(rgba, np.uint8)))[None]
    with torch.no_grad(), evaluating(model), autocast(model, device):
        return model.encoder(model.batch_inputs({"image": image}, device)).float()


def refine_to_silhouette(
    model: torch.nn.Module,
    rgba,
    view,
    config: RefineConfig = RefineConfig(steps=100),
    latent: torch.Tensor | None = None,
    progress: bool | None = None,
) -> Refined:
    """Refine a single-view network's code so the decoded surface, seen from ``view``, fills the render's silhouette.

    Adam on the 2-D Chamfer distance between the decoded surface's points, projected through the render's camera
    (:func:`render_frame`, :func:`project`), and the silhouette's pixels (:func:`silhouette`).

    Args:
        model: a trained single-view network (AtlasNet or the Points baseline: its decoder reads the code the same
            way, so the two single-view networks can be compared with it); never changed.
        rgba: the render, a uint8 array [H, H, 4] with a transparent background (the alpha marks the object).
        view: the camera: (azimuth, elevation) in degrees, or a whole ``rendering_metadata.txt`` row (azimuth,
            elevation, in-plane rotation, distance, field of view in degrees) of this project's renders; an
            in-plane rotation other than 0, or a camera that does not frame the unit ball, raises ``InputError``.
        config: a :class:`RefineConfig` with ``what="latent"`` only: a decoder copy free to bend would fit the
            outline with any depth.
        latent: the starting code [1, L]; by default the network's own code of the image (:func:`image_code`).
        progress: a tqdm bar; None: only when run interactively.

    Returns:
        A :class:`Refined` holding ``model`` itself and the refined code; ``losses`` records the 2-D Chamfer
        distance (in :func:`project`'s image coordinates) before each step.
    """
    _check_single_view(model, "refine_to_silhouette")
    if config.what != "latent":
        raise ValueError(
            "refine_to_silhouette moves only the code (what='latent'): one view does not constrain "
            "the depth that a decoder copy could bend"
        )
    view = list(checks.camera_view(view, "refine_to_silhouette: view"))
    azimuth, elevation = view[:2]
    distance, fov = (view[3], view[4]) if len(view) == 5 else (DISTANCE, FOV_DEGREES)
    if len(view) == 5 and view[2] != 0:
        raise checks.InputError(f"refine_to_silhouette: in-plane rotation {view[2]} is not supported (only 0)")
    if not 0 < fov < 180 or distance * np.sin(np.deg2rad(fov / 2)) < 1:
        # 3D-R2N2's own ShapeNet renders write a distance *ratio* (~0.6-0.9) there, for models in ShapeNet's frame:
        # read as this camera, it would sit inside the shape
        raise checks.InputError(
            f"refine_to_silhouette: a camera at distance {distance:g} with a {fov:g} degree "
            "field of view does not frame the shape the way this project's renders do (the "
            "shape scaled into the unit ball, the whole ball in view): other renderers' "
            "metadata (e.g. 3D-R2N2's distance ratios) describe another camera"
        )
    device = next(model.parameters()).device
    target = torch.from_numpy(silhouette(rgba)).to(device)[None]
    if latent is None:
        latent = image_code(model, rgba)
    start = latent.detach().float().clone().to(device)
    if start.shape != (1, model.cfg.latent_dim):
        raise ValueError(f"refine_to_silhouette: latent must be [1, {model.cfg.latent_dim}], got {tuple(start.shape)}")
    code = torch.nn.Parameter(start)
    opt = torch.optim.Adam([code], lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed)
    result = Refined(model, code.data, config)
    if progress is None:
        progress = _interactive()
    started = time.perf_counter()

    def loss_of(step: int) -> torch.Tensor:
        with autocast(model, device):
            pred = model.sample(code, config.n_points, gen)
        # positions only: the Points baseline + normals decodes [1, N, 6]
        seen = project(render_frame(pred.float()[..., :3]), azimuth, elevation, distance, fov)
        return chamfer_distance(seen, target).loss

    # the shipped decoder accumulates no gradient
    with evaluating(model), _trainable(model.code_reader(), False):
        history = _descend(opt, loss_of, config.steps, "refining to the silhouette", progress)
    result.losses = [h[0] for h in history]
    result.latent = code.detach()
    result.seconds = time.perf_counter() - started
    return result


def _interactive() -> bool:
    return hasattr(sys, "ps1") or "ipykernel" in sys.modules
