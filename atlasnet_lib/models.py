"""AtlasNet's networks: PointNet and ResNet-18 encoders, the K-patch decoder, and the Points baseline.

The decoder evaluates all K patch MLPs in one batched matmul: every layer's weights are stored as [K, out, in] and
applied with ``torch.baddbmm`` to activations laid out [K, channels, B*P] -- channels-first like the official
Conv1d modules, so batch-norm over (shape, point) for every (patch, channel) is one fused ``F.batch_norm`` call on a
[1, K*C, B*P] view. That is numerically the same network as the official "one nn.Module per patch, Python loop"
(tests/test_models.py checks it against such a loop with the same weights).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from . import precision
from .checks import InputError
from .config import AtlasNetConfig
from .data.humans import reference_human
from .data.meshes import load_mesh
from .data.transforms import normalize
from .meshing import decode_grid
from .record import NetworkRecord
from .templates import template_grid, template_samples

__all__ = [
    "PointNetEncoder",
    "ResNet18Encoder",
    "PatchDecoder",
    "ShapeNetwork",
    "AtlasNet",
    "AtlasMesh",
    "PointsBaseline",
    "build_encoder",
    "build_model",
    "count_parameters",
    "predict_points",
    "unwrap",
    "autocast",
    "evaluating",
    "check_network",
]

# In place where the op allows it: no backward needs the activation's input (a BN or matmul output), so the
# activation reuses its buffer instead of allocating a fresh [K, C, B*P] one at every layer.
_ACTIVATIONS = {"relu": lambda h: F.relu(h, inplace=True), "softplus": F.softplus, "tanh": torch.tanh_}


def count_parameters(module: nn.Module) -> int:
    """The number of scalar parameters of ``module`` (every ``nn.Parameter``, trainable or frozen)."""
    return sum(p.numel() for p in module.parameters())


class PointNetEncoder(nn.Module):
    """PointNet as in the official code: point clouds [B, N, 3] -> latent codes [B, L].

    A shared per-point MLP 3-64-128-P with BN (ReLU between its layers, none before the pool), a max-pool over the
    points, then Linear(P, L) and Linear(L, L), each with a normalisation and ReLU. The official code pools
    P = L = 1024 features.

    Args:
        latent_dim: L, the size of the code.
        widths: the shared MLP's widths before its last layer (of width P).
        in_dim: coordinates per input point.
        batch_norm: batch-norm after every point layer (and, with ``fc_norm="batch"``, every FC layer); False: none.
        pool_dim: P, the number of features max-pooled; 0 (default): L. A wide P lets a small latent come from a
            wide pooled feature.
        fc_norm: the two FC layers' normalisation: "batch" (as the point layers), "layer" (``nn.LayerNorm``, per
            shape) or "none".

    The shared MLP is written as Linear layers on the [B*N, C] matrix of all points rather than the official
    kernel-1 Conv1d: the same function (BN statistics over every point of the batch, per channel), computed as one
    large GEMM per layer, which is faster on CPU than the 1x1 convolution.
    """

    def __init__(
        self,
        latent_dim: int = 1024,
        widths: tuple[int, ...] = (64, 128),
        in_dim: int = 3,
        batch_norm: bool = True,
        pool_dim: int = 0,
        fc_norm: str = "batch",
    ):
        super().__init__()
        pool_dim = pool_dim or latent_dim  # 0: pool as many features as the latent has
        dims = (in_dim, *widths, pool_dim)
        norm = nn.BatchNorm1d if batch_norm else (lambda _: nn.Identity())
        self.point_layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))
        self.point_bns = nn.ModuleList(norm(b) for b in dims[1:])
        self.fcs = nn.ModuleList([nn.Linear(pool_dim, latent_dim), nn.Linear(latent_dim, latent_dim)])
        # The two FC layers see one vector per shape: their batch statistics come from only batch_size shapes,
        # where the point layers' come from every point of the batch. fc_norm chooses their
        # normalisation: "batch" (the official code), "layer" (per shape, no batch statistics) or "none".
        fc = {"batch": norm, "layer": nn.LayerNorm, "none": lambda _: nn.Identity()}[fc_norm]
        self.fc_bns = nn.ModuleList(fc(latent_dim) for _ in range(2))
        self.in_dim = in_dim

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """Point clouds [B, N, in_dim] (any N) -> latent codes [B, L]; any other shape is a ``ValueError``."""
        if points.dim() != 3 or points.shape[-1] != self.in_dim:
            raise ValueError(f"PointNetEncoder expects points [B, N, {self.in_dim}], got {tuple(points.shape)}")
        B, N, _ = points.shape
        x = points.reshape(B * N, self.in_dim)
        last = len(self.point_layers) - 1
        for i, (layer, bn) in enumerate(zip(self.point_layers, self.point_bns)):
            x = bn(layer(x))
            if i < last:  # the official code has no ReLU before the max-pool
                x = F.relu(x, inplace=True)
        x = x.view(B, N, -1).max(dim=1).values
        for fc, bn in zip(self.fcs, self.fc_bns):
            x = F.relu(bn(fc(x)), inplace=True)
        return x


def _image_norm(kind: str, channels: int) -> nn.Module:
    """ResNet's normalisation: "batch" (torchvision's BatchNorm2d) or "group" (GroupNorm, Wu & He 2018: statistics
    of each image alone, up to 32 groups of at least 2 channels), which has no batch statistics to mis-estimate."""
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "group":
        return nn.GroupNorm(max(1, min(32, channels // 2)), channels)
    raise ValueError(f"ResNet18Encoder: norm must be 'batch' or 'group', got {kind!r}")


class _BasicBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, stride: int, norm: str = "batch"):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = _image_norm(norm, c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = _image_norm(norm, c_out)
        self.down = None
        if stride != 1 or c_in != c_out:
            self.down = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), _image_norm(norm, c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return F.relu(out + (x if self.down is None else self.down(x)))


class ResNet18Encoder(nn.Module):
    """ResNet-18 (He et al. 2016) as an image encoder: RGB images [B, 3, H, W] -> latent codes [B, L].

    Its classifier is replaced by Linear(8 * width, L) after the global average pool, so any H, W works (224 x 224
    in the paper). Written here because torchvision does not install beside the CPU torch build.

    Args:
        latent_dim: L, the size of the code.
        width: channels of the first stage, doubled at each of the three others. ``width=64`` gives exactly
            torchvision's resnet18(num_classes=L) layers and initialisation; a smaller width keeps the 18-layer
            structure with fewer channels (the laptop preset).
        norm: "batch" (BatchNorm2d, the standard network) or "group" (every BatchNorm2d replaced by a GroupNorm:
            statistics of each image alone).
    """

    def __init__(self, latent_dim: int = 1024, width: int = 64, norm: str = "batch"):
        super().__init__()
        w = width
        self.stem = nn.Sequential(
            nn.Conv2d(3, w, 7, 2, 3, bias=False), _image_norm(norm, w), nn.ReLU(inplace=True), nn.MaxPool2d(3, 2, 1)
        )
        layers, c_in = [], w
        for c_out, stride in ((w, 1), (2 * w, 2), (4 * w, 2), (8 * w, 2)):
            layers += [_BasicBlock(c_in, c_out, stride, norm), _BasicBlock(c_out, c_out, 1, norm)]
            c_in = c_out
        self.layers = nn.Sequential(*layers)
        self.fc = nn.Linear(8 * w, latent_dim)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, (nn.BatchNorm2d, nn.GroupNorm)):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """RGB images [B, 3, H, W] -> latent codes [B, L]; any other shape is a ``ValueError``."""
        if images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(f"ResNet18Encoder expects RGB images [B, 3, H, W], got {tuple(images.shape)}")
        x = self.layers(self.stem(images))
        return self.fc(torch.flatten(F.adaptive_avg_pool2d(x, 1), 1))


class PatchDecoder(nn.Module):
    """K patch MLPs R^d -> R^3 conditioned on a latent code, all patches in one batched matmul per layer.

    Args:
        n_patches: K, one MLP per patch.
        template_dim: d, the dimension of a template sample (2 square, 3 sphere or mesh).
        latent_dim: L, the size of the code.
        widths: the hidden widths of each MLP (the output layer, of width 3, comes after them).
        latent_injection: "concat": layer 1 sees [p, z] (the paper); "add": layer 1 maps p to L channels and z is
            added (the official master; needs ``widths[0] == latent_dim``).
        batch_norm: batch-norm after every hidden layer, statistics over (shape, point) per (patch, channel).
        activation: the hidden activation, "relu", "softplus" or "tanh".
        output_activation: "tanh" (coordinates in (-1, 1)) or "none".

    With "concat", layer 1's weight is split into a d-column part for the template point and an L-column part for
    z, so z's product is computed once per shape instead of once per point -- the same function, fewer FLOPs.

    An AtlasNet's decoder comes from its config (:meth:`from_config`), which also sets ``residual`` for a sphere or
    mesh template with ``template_residual``: the MLP's output is then a displacement added to the template point.
    """

    # The batch-norm constants: torch's BatchNorm1d defaults, those of the official code's layers.
    eps, momentum = 1e-5, 0.1

    def __init__(
        self,
        n_patches: int,
        template_dim: int,
        latent_dim: int,
        widths: tuple[int, ...],
        latent_injection: str = "concat",
        batch_norm: bool = True,
        activation: str = "relu",
        output_activation: str = "tanh",
    ):
        super().__init__()
        self.residual = False
        if latent_injection == "add" and widths[0] != latent_dim:
            raise ValueError(f"latent_injection='add' needs widths[0] == latent_dim, got {widths[0]} != {latent_dim}")
        self.n_patches, self.template_dim, self.latent_dim = n_patches, template_dim, latent_dim
        self.widths, self.latent_injection = tuple(widths), latent_injection
        self.batch_norm, self.act = batch_norm, _ACTIVATIONS[activation]
        self.output_tanh = output_activation == "tanh"
        K = n_patches
        fan_in_first = template_dim + (latent_dim if latent_injection == "concat" else 0)
        dims = (*widths, 3)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        # PyTorch's Conv1d/Linear default init: U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and biases.
        for i, c_out in enumerate(dims):
            c_in = template_dim if i == 0 else dims[i - 1]
            bound = 1.0 / math.sqrt(fan_in_first if i == 0 else c_in)
            self.weights.append(nn.Parameter(torch.empty(K, c_out, c_in).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(K, c_out).uniform_(-bound, bound)))
        if latent_injection == "concat":
            bound = 1.0 / math.sqrt(fan_in_first)
            self.latent_weight = nn.Parameter(torch.empty(K, widths[0], latent_dim).uniform_(-bound, bound))
        if batch_norm:
            self.bn_weights = nn.ParameterList(nn.Parameter(torch.ones(K * w)) for w in widths)
            self.bn_biases = nn.ParameterList(nn.Parameter(torch.zeros(K * w)) for w in widths)
            for i, w in enumerate(widths):
                self.register_buffer(f"running_mean_{i}", torch.zeros(K * w))
                self.register_buffer(f"running_var_{i}", torch.ones(K * w))
            self.register_buffer("num_batches_tracked", torch.tensor(0, dtype=torch.long))

    @classmethod
    def from_config(cls, cfg: AtlasNetConfig, n_patches: int | None = None) -> PatchDecoder:
        """The decoder of an AtlasNet built from ``cfg``; ``n_patches`` (default ``cfg.n_patches``) gives a copy with
        fewer patches. The config's own checks cover a residual decoder's 3-D template."""
        decoder = cls(
            n_patches or cfg.n_patches,
            cfg.template_dim,
            cfg.latent_dim,
            cfg.decoder_widths,
            cfg.latent_injection,
            cfg.batch_norm,
            cfg.activation,
            cfg.output_activation,
        )
        decoder.residual = cfg.template_residual
        return decoder

    def reset_running_stats(self) -> None:
        """As ``nn.BatchNorm1d.reset_running_stats``: mean 0, variance 1, no batches seen."""
        if self.batch_norm:
            for i in range(len(self.widths)):
                getattr(self, f"running_mean_{i}").zero_()
                getattr(self, f"running_var_{i}").fill_(1.0)
            self.num_batches_tracked.zero_()

    def _norm_act(self, h: torch.Tensor, i: int) -> torch.Tensor:
        K, C, N = h.shape
        if self.batch_norm:
            # momentum None: a cumulative average, as nn.BatchNorm1d (precise batch-norm sets it so)
            momentum = self.momentum if self.momentum is not None else 1.0 / max(1, int(self.num_batches_tracked))
            h = F.batch_norm(
                h.reshape(1, K * C, N),
                getattr(self, f"running_mean_{i}"),
                getattr(self, f"running_var_{i}"),
                self.bn_weights[i],
                self.bn_biases[i],
                self.training,
                momentum,
                self.eps,
            )
        # The activation runs on the base tensor, never in place on a view: autograd would otherwise record a
        # CopySlices node that clones the whole gradient in backward.
        return self.act(h).view(K, C, N)

    def forward(self, samples: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """The K patches' points at the template samples, for each code.

        Args:
            samples: FloatTensor of shape (B, K, P, d), template points (uv in [0, 1]^2, or points of the sphere or
                template mesh).
            latent: FloatTensor of shape (B, L), one code per shape.

        Returns:
            FloatTensor of shape (B, K, P, 3): point p of patch k is the image of ``samples[:, k, p]``, in the
            network's frame (the unit ball). Under autocast the output layer runs in float32.
        """
        B, K, P, d = samples.shape
        if K != self.n_patches or d != self.template_dim:
            raise ValueError(
                f"PatchDecoder expects samples [B, {self.n_patches}, P, {self.template_dim}], "
                f"got {tuple(samples.shape)}"
            )
        if latent.shape != (B, self.latent_dim):
            raise ValueError(f"PatchDecoder expects latent [{B}, {self.latent_dim}], got {tuple(latent.shape)}")
        if self.batch_norm and self.training:
            self.num_batches_tracked += 1
        x = samples.permute(1, 3, 0, 2).reshape(K, d, B * P)  # column n = b * P + p
        n_layers = len(self.weights)
        for i in range(n_layers):
            if i == n_layers - 1 and torch.is_autocast_enabled(x.device.type):
                # The output layer (C -> 3, a sliver of the FLOPs) in float32 under autocast: the coordinates keep
                # float32 resolution instead of bfloat16's 3 significant digits.
                with torch.autocast(x.device.type, enabled=False):
                    h = torch.baddbmm(self.biases[i].unsqueeze(-1), self.weights[i], x.float())
            else:
                h = torch.baddbmm(self.biases[i].unsqueeze(-1), self.weights[i], x)
            if i == 0:
                z = latent.t() if self.latent_injection == "add" else torch.matmul(self.latent_weight, latent.t())
                h = (h.view(K, -1, B, P) + z.expand(K, -1, -1).unsqueeze(-1)).view(K, -1, B * P)
            x = self._norm_act(h, i) if i < n_layers - 1 else h
        if self.output_tanh:
            x = torch.tanh(x)
        out = x.view(K, 3, B, P).permute(2, 0, 3, 1)
        # residual: the MLP predicts a displacement of the template point, so the untrained network is the template
        return out + samples if self.residual else out


class ShapeNetwork(nn.Module):
    """What every network of the project answers, whatever its kind (AtlasNet or the Points baseline, a point or an
    image encoder). Callers ask the network, never its class:

    Capabilities
        ``has_surface``  True when the decoder maps a template to a surface (AtlasNet): ``generate_mesh`` works and
                         the output has patches, faces and template coordinates; False for a point cloud.
        ``reads_images`` True for a single-view network (ResNet-18 on [B, 3, S, S] images); False for PointNet on
                         point clouds [B, N, 3].
        ``has_normals``  True when the output carries a normal per point ([B, N, 6]: xyz, 0.1 * unit normal).

    Calls (frames: the network's own, the unit ball, +Y up)
        ``batch_inputs(batch)``   a dataset batch -> the encoder's input on the model's device
        ``batch_targets(batch)``  a dataset batch -> the points the output is compared with [B, N, 3 or 6]
        ``encode(inputs)``        inputs -> latent codes [B, L], no gradient; the network must be in eval mode
                                  (``model.eval()``; ``build_model`` returns one in training mode)
        ``template_samples(B)``   what the decoder reads besides the code: template samples [B, K, P, d], random
                                  or (``regular=True``) the regular grid; None for a point cloud
        ``decode(latent)``        codes -> the decoder's output: [B, K, P, 3] per patch at template samples (default:
                                  the regular grid) for a surface, [B, N, 3 or 6] for a point cloud
        ``sample(latent, n)``     codes -> points drawn anew from the decoded shapes [B, N, 3 or 6] (differentiable)
        ``grid_points(latent)``   codes -> points on the template's regular grid [B, N, 3 or 6] (differentiable)
        ``points_at(latent, s)``  codes -> points at given template samples [B, N, 3 or 6] (differentiable)
        ``predict(inputs)``       inputs -> points [B, N, 3 or 6] (regular grid by default), no gradient
        ``code_reader()``         the layers that read the code (what test-time refinement may copy and tune)
    """

    cfg: AtlasNetConfig
    # The precision asked for where the network trains and refines (and searches orientations): "auto", "fp32",
    # "bf16", or None for $ATLASNET_PRECISION, else "auto"; ``run_precision`` is what that gives on its device.
    precision: str | None = None
    # What the network is and where it came from (atlasnet_lib.record): every loader fills it; a network built
    # here, not loaded, has an empty one.
    record: NetworkRecord

    def __init__(self) -> None:
        super().__init__()
        self.record = NetworkRecord()

    @property
    def trained_precision(self) -> str | None:
        """What its checkpoint was trained with (``record.precision``): "fp32", "bf16", or e.g. "bf16, then fp32"
        for a run resumed at another precision; None when not known."""
        return self.record.precision

    @property
    def run_precision(self) -> str:
        """The precision ("fp32" or "bf16") this network's training steps, refinement and orientation search run at
        on its device: :func:`atlasnet_lib.precision.resolve` of :attr:`precision`."""
        return precision.resolve(self.precision, self.device)

    @property
    def has_surface(self) -> bool:
        """True when the decoder maps a template to a surface (AtlasNet, :meth:`generate_mesh` works)."""
        raise NotImplementedError

    @property
    def reads_images(self) -> bool:
        """True for a single-view network (ResNet-18 on renders), False for PointNet on point clouds."""
        return self.cfg.encoder == "resnet18"

    @property
    def has_normals(self) -> bool:
        """True when each output point carries a normal ([B, N, 6]: xyz, 0.1 * unit normal)."""
        return False

    @property
    def device(self) -> torch.device:
        """The device of the network's parameters."""
        return next(self.parameters()).device

    def batch_inputs(self, batch: dict, device: torch.device | str | None = None) -> torch.Tensor:
        """The encoder's input from a dataset batch: the point cloud [B, N, 3], or the render resized to
        ``cfg.image_size`` [B, 3, S, S]; on ``device`` (default: the model's)."""
        device = self.device if device is None else device
        if not self.reads_images:
            return batch["points"].to(device)
        if "image" not in batch:
            raise InputError("a single-view network reads renders: this dataset's items have no 'image'")
        image = batch["image"].to(device)
        if image.shape[-1] != self.cfg.image_size or image.shape[-2] != self.cfg.image_size:
            image = F.interpolate(
                image, size=(self.cfg.image_size, self.cfg.image_size), mode="bilinear", align_corners=False
            )
        return image

    def batch_targets(self, batch: dict, device: torch.device | str | None = None) -> torch.Tensor:
        """The Chamfer target of a dataset batch: points [B, N, 3], or [B, N, 6] with normals scaled to 0.1 when
        the output has normals."""
        device = self.device if device is None else device
        points = batch["points"].to(device)
        if self.has_normals:
            if "normals" not in batch:
                raise InputError("this network predicts normals: the dataset's items have no 'normals'")
            return torch.cat([points, 0.1 * batch["normals"].to(device)], dim=-1)
        return points

    @torch.no_grad()
    def encode(self, inputs) -> torch.Tensor:
        """Latent codes [B, L] of inputs, on the model's device: point clouds [B, N, 3] (PointNet) or images
        [B, 3, S, S] (ResNet-18, at ``cfg.image_size`` as :meth:`batch_inputs` makes them); one input without the
        batch axis ([N, 3] or [3, S, S]) gives [1, L]."""
        if self.training:
            # Batch-norm in training mode would normalise by this batch's statistics and update the running ones.
            raise InputError("encode: the model is in training mode; call model.eval() first")
        x = torch.as_tensor(inputs)
        if x.dim() == (3 if self.reads_images else 2):
            x = x[None]
        return self.encoder(x.to(self.device, torch.float32))

    def template_samples(
        self, batch: int, n_points: int | None = None, regular: bool = False, generator: torch.Generator | None = None
    ) -> torch.Tensor | None:
        """What the decoder reads besides the code: template samples [B, K, P, d] (random, or the regular grid);
        None for a network without a template."""
        return None

    def sample(
        self, latent: torch.Tensor, n_points: int | None = None, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Points [B, N, 3 or 6] of the shapes decoded from ``latent`` [B, L], drawn anew from ``generator``
        (a surface: ``n_points`` fresh template samples; a point cloud: its points)."""
        samples = self.template_samples(latent.shape[0], n_points, False, generator)
        return self.points_at(latent, samples)

    def grid_points(self, latent: torch.Tensor, n_points: int | None = None) -> torch.Tensor:
        """Points [B, N, 3 or 6] of the decoded shapes on the template's regular grid (a point cloud: its points)."""
        return self.points_at(latent, self.template_samples(latent.shape[0], n_points, True))

    def points_at(self, latent: torch.Tensor, samples: torch.Tensor | None) -> torch.Tensor:
        """Points [B, N, 3 or 6] of the shapes ``latent`` [B, L] at template ``samples`` [B, K, P, d] (from
        :meth:`template_samples`; None for a point cloud, which has no template): :meth:`decode` with the patches
        flattened into one point set (differentiable)."""
        raise NotImplementedError

    @torch.no_grad()
    def predict(self, inputs, n_points: int | None = None, regular: bool = True) -> torch.Tensor:
        """Points [B, N, 3 or 6] reconstructed from ``inputs`` (eval mode): the regular grid by default."""
        z = self.encode(inputs)
        return self.grid_points(z, n_points) if regular else self.sample(z, n_points)

    def code_reader(self) -> nn.Module:
        """The layers that read the latent code: test-time refinement tunes a copy of them."""
        raise NotImplementedError

    def generate_mesh(self, latent: torch.Tensor, n_points: int, chunk: int = 20_000) -> AtlasMesh:
        """One shape's surface as a mesh (:meth:`AtlasNet.generate_mesh`); a network without a surface raises
        ``InputError``."""
        raise InputError(
            f"{self.kind} decodes a point cloud, not a surface: it has no mesh (use grid_points or "
            "predict for its points)"
        )

    @property
    def kind(self) -> str:
        """What the network is, in words: e.g. "AtlasNet, 25 square patches, point encoder"."""
        reads = "image encoder" if self.reads_images else "point encoder"
        if not self.has_surface:
            return f"Points baseline{' + normals' if self.has_normals else ''}, {reads}"
        shape = {
            "square": f"{self.cfg.n_patches} square patch{'es' if self.cfg.n_patches > 1 else ''}",
            "sphere": "a sphere",
            "mesh": f"a template mesh ({self.cfg.template_mesh})",
        }[self.cfg.template]
        return f"AtlasNet, {shape}, {reads}"


@contextlib.contextmanager
def evaluating(model: torch.nn.Module):
    """Context manager: ``model`` in eval mode for the block (batch-norm reads its running statistics, never updates
    them), then each layer's mode as the caller had it (a frozen decoder in eval mode inside a network in training
    mode stays so). Yields ``model``."""
    modes = [(m, m.training) for m in model.modules()]
    model.eval()
    try:
        yield model
    finally:
        for m, training in modes:
            m.training = training


def autocast(model: ShapeNetwork | str | None, device: torch.device | str):
    """The context a network runs in on ``device``: bfloat16 autocast where :func:`atlasnet_lib.precision.resolve`
    gives ``"bf16"`` for the network's ``precision`` (or a precision given as such), else a no-op."""
    if isinstance(model, nn.Module):
        model = unwrap(model).precision
    return precision.autocast(model, device)


def unwrap(model: nn.Module) -> ShapeNetwork:
    """The network inside a ``DistributedDataParallel`` (or ``DataParallel``) wrapper, or the model itself."""
    return model.module if isinstance(model, (nn.parallel.DistributedDataParallel, nn.DataParallel)) else model


def check_network(model, who: str) -> ShapeNetwork:
    """``model`` when it is one of the project's networks, else a ``TypeError`` naming ``who`` asked."""
    if not isinstance(model, ShapeNetwork):
        raise TypeError(
            f"{who} expects one of atlasnet_lib's networks (AtlasNet or the Points baseline, e.g. from "
            f"atlasnet_lib.pretrained or atlasnet_lib.load), got {type(model).__name__}"
        )
    return model


def predict_points(
    model: nn.Module,
    inputs: torch.Tensor,
    regular: bool = False,
    n_points: int | None = None,
    generator: torch.Generator | None = None,
    with_latent: bool = False,
):
    """Generated points through ``model``'s forward, so a DDP wrapper synchronises the gradients (training).

    Args:
        model: a :class:`ShapeNetwork`, or one wrapped in ``DistributedDataParallel`` / ``DataParallel``.
        inputs: the encoder's input, point clouds [B, N_in, 3] or images [B, 3, S, S]
            (:meth:`ShapeNetwork.batch_inputs`).
        regular: sample the template on its regular grid instead of at random.
        n_points: points per shape (default: ``cfg.n_points``; a Points baseline always gives its own N).
        generator: draws the random template samples only; the training noise on the code draws from the global
            generator.
        with_latent: also return the codes.

    Returns:
        FloatTensor of shape (B, N, 3), or (B, N, 6) for a network with normals, with gradients; with
        ``with_latent``, (points, codes [B, L]). Without a wrapper and gradients, :meth:`ShapeNetwork.predict` is
        the same.
    """
    samples = unwrap(model).template_samples(inputs.shape[0], n_points, regular, generator)
    out, latent = model(inputs, samples=samples, with_latent=True)
    out = out.reshape(inputs.shape[0], -1, out.shape[-1])
    return (out, latent) if with_latent else out


@dataclass
class AtlasMesh:
    """One shape's generated surface (:meth:`AtlasNet.generate_mesh`) that remembers where each vertex comes from
    on the template: vertex j is the decoder's image of template sample ``uv[j]`` on patch ``patch_ids[j]``."""

    vertices: np.ndarray  # [n, 3] float32
    faces: np.ndarray  # [m, 3] int64: the template's regular triangulation, carried to 3D
    patch_ids: np.ndarray  # [n] int64
    uv: np.ndarray  # [n, d] float32 template sample: d = 2 (square patches), 3 (sphere, mesh template)
    template: str  # "square", "sphere" or "mesh"


def _noisy(latent: torch.Tensor, std: float, training: bool, generator: torch.Generator | None = None):
    """The code the decoder reads: at training, with ``latent_noise`` > 0, plus Gaussian noise of that std -- so the
    decoder learns to draw a shape from a neighbourhood of its code, not the code alone (the encoder's codes of
    unseen shapes are off by more than its codes of training shapes)."""
    if not (training and std):
        return latent
    noise = torch.randn(latent.shape, generator=generator, device=latent.device, dtype=torch.float32)
    return latent + std * noise.to(latent.dtype)


class AtlasNet(ShapeNetwork):
    """AtlasNet: an encoder (PointNet or ResNet-18) and a K-patch, sphere or mesh-template :class:`PatchDecoder`.

    ``forward(inputs)`` draws fresh random template samples per shape (training); pass ``samples`` (e.g. a regular
    grid from ``templates.template_grid`` broadcast to [B, K, P, d]) for evaluation. ``encode(inputs)`` gives the
    latent codes and ``generate_mesh(latent, n)`` one shape's surface as a mesh (paper section 4.3).

    Args:
        cfg: the network's config (``cfg.model == "atlasnet"``).
        template_mesh: (V, F) of the template for ``template="mesh"``, instead of loading ``cfg.template_mesh``.
            Either way it is stored as buffers, so a checkpoint needs no external file.
    """

    def __init__(self, cfg: AtlasNetConfig, template_mesh: tuple | None = None):
        super().__init__()
        if cfg.model != "atlasnet":
            raise ValueError(f"AtlasNet built from a config with model={cfg.model!r}")
        self.cfg = cfg
        self.encoder = build_encoder(cfg)
        self.decoder = PatchDecoder.from_config(cfg)
        if cfg.template == "mesh":
            # The template travels with the weights (buffers), so a checkpoint needs no external file.
            vertices, faces = template_mesh if template_mesh is not None else load_template_mesh(cfg.template_mesh)
            self.register_buffer("template_V", torch.as_tensor(np.asarray(vertices), dtype=torch.float32))
            self.register_buffer("template_F", torch.as_tensor(np.asarray(faces), dtype=torch.long))

    @property
    def template_mesh(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """The template mesh (V [n, 3] float32, F [m, 3] int64, buffers on the model's device) for
        ``template="mesh"``; None for the square and sphere templates."""
        return (self.template_V, self.template_F) if self.cfg.template == "mesh" else None

    def template_grid(self, n_points: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Regular template samples [K, P, d] and their faces, for evaluation and meshing."""
        mesh = self.template_mesh
        mesh = None if mesh is None else (mesh[0].cpu().numpy(), mesh[1].cpu().numpy())
        return template_grid(self.cfg.template, self.cfg.n_patches, n_points or self.cfg.n_points, mesh)

    def decode(self, latent: torch.Tensor, samples: torch.Tensor | None = None) -> torch.Tensor:
        """Codes [B, L] at template ``samples`` [B, K, P, d] (default: the regular grid of ``cfg.n_points``) ->
        points [B, K, P, 3], patch by patch."""
        if samples is None:
            samples = self.template_samples(latent.shape[0], regular=True)
        return self.decoder(samples, latent)

    has_surface = True

    def template_samples(
        self, batch: int, n_points: int | None = None, regular: bool = False, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Template samples [B, K, P, d] on the model's device for ``n_points`` in all (default ``cfg.n_points``):
        drawn anew for every shape from ``generator``, or (``regular``) the regular grid, the same for every shape."""
        if regular:
            grid, _ = self.template_grid(n_points)
            return torch.from_numpy(grid).to(self.device).expand(batch, -1, -1, -1)
        return template_samples(
            self.cfg.template,
            batch,
            self.cfg.n_patches,
            n_points or self.cfg.n_points,
            generator,
            self.device,
            self.template_mesh,
        )

    def points_at(self, latent: torch.Tensor, samples: torch.Tensor) -> torch.Tensor:
        """Points [B, K*P, 3] of the codes [B, L] at template ``samples`` [B, K, P, d], patch after patch."""
        return self.decode(latent, samples).reshape(latent.shape[0], -1, 3)

    def code_reader(self) -> nn.Module:
        """The layers that read the code: the whole patch decoder."""
        return self.decoder

    @torch.no_grad()
    def generate_mesh(self, latent: torch.Tensor, n_points: int, chunk: int = 20_000) -> AtlasMesh:
        """One shape's surface: the template's regular grid decoded at one code -- the paper's meshing, section 4.3.

        Args:
            latent: one code, [L] or [1, L] (e.g. ``model.encode(x)`` for one input).
            n_points: the mesh has at least this many vertices.
            chunk: template samples decoded at a time, so a very fine mesh needs memory for one chunk of
                activations only.

        Returns:
            An :class:`AtlasMesh` of CPU arrays, in the network's frame. The model must be in eval mode; a bad code is
            an ``InputError``.

        Runs on the model's device, in float32 whatever precision the network runs at: meshes are measured (Metro)
        beside the float32 Chamfer of ``evaluation.evaluate``, so they decode the same function."""
        if self.training:
            # Batch-norm in training mode would normalise by the grid's own statistics and update the running ones.
            raise InputError("generate_mesh: the model is in training mode; call model.eval() first")
        z = torch.as_tensor(latent).detach()
        if z.dim() == 1:
            z = z[None]
        if z.dim() != 2 or z.shape[0] != 1:
            raise InputError(
                f"generate_mesh meshes one shape: expected one latent code [L] or [1, L], got shape "
                f"{tuple(z.shape)} (call it once per shape)"
            )
        if z.shape[1] != self.cfg.latent_dim:
            raise InputError(
                f"generate_mesh: the latent code has {z.shape[1]} values, the model expects "
                f"latent_dim={self.cfg.latent_dim}"
            )
        if not torch.isfinite(z).all():
            raise InputError("generate_mesh: the latent code contains NaN or Inf")
        device = next(self.parameters()).device
        z = z.to(device, torch.float32)
        grid, faces = self.template_grid(n_points)  # [K, P, d]
        K, P, d = grid.shape
        vertices = decode_grid(lambda s: self.decode(z, s), grid, chunk, device)
        return AtlasMesh(
            vertices,
            np.asarray(faces, np.int64),
            np.repeat(np.arange(K), P),
            grid.reshape(-1, d).astype(np.float32),
            self.cfg.template,
        )

    def forward(
        self,
        inputs: torch.Tensor,
        samples: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
        with_latent: bool = False,
    ):
        """Decoded points [B, K, P, 3] of ``inputs`` (point clouds [B, N, 3] or images [B, 3, S, S]) at template
        ``samples`` [B, K, P, d] (default: drawn anew per shape from ``generator``); with ``with_latent``, (points,
        latent codes [B, L]). At training the decoder reads the code plus Gaussian noise of std
        ``cfg.latent_noise``."""
        latent = self.encoder(inputs)
        if samples is None:
            samples = self.template_samples(latent.shape[0], generator=generator)
        out = self.decoder(samples, _noisy(latent, self.cfg.latent_noise, self.training, generator))
        return (out, latent) if with_latent else out


class PointsBaseline(ShapeNetwork):
    """The paper's "Points baseline" (Figure 2): encoder, then FC 1024-512-256 (BN + ReLU; ``baseline_widths``,
    ``batch_norm``) and FC to N x 3 with tanh, N = ``cfg.n_points``. With ``predict_normals`` the output is N x 6:
    tanh positions and normals scaled to length 0.1, the trade-off the paper found best for Chamfer in 6-D."""

    def __init__(self, cfg: AtlasNetConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = build_encoder(cfg)
        dims = (cfg.latent_dim, *cfg.baseline_widths)
        self.fcs = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))
        self.bns = nn.ModuleList((nn.BatchNorm1d(b) if cfg.batch_norm else nn.Identity()) for b in dims[1:])
        self.out_dim = 6 if cfg.predict_normals else 3
        self.out = nn.Linear(dims[-1], cfg.n_points * self.out_dim)

    has_surface = False

    @property
    def has_normals(self) -> bool:
        """True with ``cfg.predict_normals``: the output is [B, N, 6]."""
        return self.cfg.predict_normals

    def forward(
        self,
        inputs: torch.Tensor,
        samples: None = None,
        generator: torch.Generator | None = None,
        with_latent: bool = False,
    ):
        """-> [B, N, 3], or [B, N, 6] (xyz, 0.1 * unit normal) with predict_normals; with ``with_latent``,
        (points, latent codes [B, L]). ``samples`` must be None (there is no template); the training noise on the
        code (``latent_noise``) draws from the global generator, not from ``generator``."""
        if samples is not None:
            raise ValueError("the Points baseline has no template: samples must be None")
        latent = self.encoder(inputs)
        out = self.decode(_noisy(latent, self.cfg.latent_noise, self.training))
        return (out, latent) if with_latent else out

    def points_at(self, latent: torch.Tensor, samples: None) -> torch.Tensor:
        """Points [B, N, 3 or 6] of the codes [B, L]; ``samples`` must be None (no template)."""
        return self.decode(latent)

    def code_reader(self) -> nn.Module:
        """The layers that read the code: the FC head (its layers, norms and output layer)."""
        return nn.ModuleList([*self.fcs, *self.bns, self.out])

    def decode(self, latent: torch.Tensor, samples: None = None) -> torch.Tensor:
        """The FC head: latent [B, L] -> [B, N, 3] (or [B, N, 6]); ``samples`` must be None (no template)."""
        if samples is not None:
            raise ValueError("the Points baseline has no template: samples must be None")
        x = latent
        for fc, bn in zip(self.fcs, self.bns):
            x = F.relu(bn(fc(x)))
        out = self.out(x).view(x.shape[0], self.cfg.n_points, self.out_dim)
        xyz = torch.tanh(out[..., :3])
        if self.out_dim == 3:
            return xyz
        return torch.cat([xyz, 0.1 * F.normalize(out[..., 3:], dim=-1)], dim=-1)


def load_template_mesh(spec: str) -> tuple[np.ndarray, np.ndarray]:
    """A template mesh normalised to the unit ball: ``"human"`` (the reference anny body) or a mesh file."""
    if spec == "human":
        vertices, faces = reference_human()
    else:
        mesh = load_mesh(spec)
        vertices, faces = mesh.V, mesh.F
    return normalize(vertices)[0], faces


def build_encoder(cfg: AtlasNetConfig) -> nn.Module:
    """The encoder ``cfg`` names: a :class:`PointNetEncoder` or a :class:`ResNet18Encoder`, with its fields."""
    if cfg.encoder == "pointnet":
        return PointNetEncoder(
            cfg.latent_dim,
            cfg.encoder_widths,
            batch_norm=cfg.encoder_batch_norm,
            pool_dim=cfg.encoder_pool_dim,
            fc_norm=cfg.encoder_fc_norm,
        )
    return ResNet18Encoder(cfg.latent_dim, cfg.resnet_width, cfg.resnet_norm)


def build_model(cfg: AtlasNetConfig, template_mesh: tuple | None = None) -> nn.Module:
    """A freshly initialised network of ``cfg``: :class:`AtlasNet` or :class:`PointsBaseline` (``cfg.model``).
    ``template_mesh``: (V, F) of a mesh template, instead of loading ``cfg.template_mesh``."""
    return AtlasNet(cfg, template_mesh) if cfg.model == "atlasnet" else PointsBaseline(cfg)
