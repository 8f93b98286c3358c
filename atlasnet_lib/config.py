"""One config for every AtlasNet model here (:class:`AtlasNetConfig`), with named presets (:func:`preset`).

``paper``    -- the CVPR 2018 paper: latent 1024 concatenated to the uv sample, decoder 1026-1026-513-256-3 with
                tanh output, 2500 training points, Adam lr 1e-3 for 150 epochs (steps at 120, 140, 145).
``official`` -- the official code's current master: the latent is added after the first layer, 1024-512-512-512-3,
                no output tanh (same sizes of input, output and latent as the paper).
``laptop``   -- a small network and a step-scheduled run, sized to train on a CPU:

  * the official layout at a quarter of its width -- latent 256 added after layer 1 of 256-128-128-3 patch MLPs
    (1.4 M parameters for 25 patches), a quarter-width ResNet-18 (``resnet_width=16``) on 128-pixel renders, the
    Points baseline's FC layers 256-256-96;
  * no batch-norm in the decoder (``batch_norm=False``): its statistics would come from 8 shapes x 40 points per
    patch; batch-norm in the PointNet encoder (``encoder_batch_norm=True``), whose point layers see every point;
  * ``precision="auto"`` (:mod:`atlasnet_lib.precision`): bf16 autocast for the networks where the CPU or GPU
    computes bf16 natively (the output layer, the Chamfer loss and every metric stay float32), float32 elsewhere;
  * batch 8 x 1,000 points (``batch_size=8``, ``train_points=1000``): many cheap steps rather than fewer large ones;
  * 8,000 optimiser steps (``steps``), 100 warm-up steps, then a cosine decay to 1e-5: scheduled by steps, not
    epochs, so a small dataset gets many passes (``epochs`` / ``lr_steps`` apply only to a run that asks for epochs).

Why each ``laptop`` setting was chosen, with the runs and figures behind it: the recipe study, ``docs/recipe.md``
(run by ``benchmarks/recipe.py``).

Augmentation is off in every preset: the object checkpoints switch on the official augmentations and two of ours
(``random_warp``, ``shape_mixing``), the single-view ones augment renders and add warped and mixed variants
(``image_augmentation``, ``warped_renders``, ``mixed_renders``), and the 2,250 anny bodies need none -- each command,
with the reason for each of its settings, is in ``scripts/train_checkpoints.py``.
"""

from __future__ import annotations

import dataclasses
import numbers
import typing
from dataclasses import dataclass

__all__ = [
    "AtlasNetConfig",
    "NetworkConfig",
    "EncoderConfig",
    "DecoderConfig",
    "TrainingConfig",
    "UnknownFields",
    "field_names",
    "PRESETS",
    "preset",
]


# The values AtlasNetConfig checks (its __post_init__), by kind.
_CHOICES = {
    "model": ("atlasnet", "points"),
    "encoder": ("pointnet", "resnet18"),
    "template": ("square", "sphere", "mesh"),
    "latent_injection": ("concat", "add"),
    "activation": ("relu", "softplus", "tanh"),
    "output_activation": ("tanh", "none"),
    "lr_schedule": ("multistep", "cosine"),
    "precision": ("auto", "fp32", "bf16"),
    "svr_loss": ("chamfer", "latent"),
    "resnet_norm": ("batch", "group"),
    "encoder_fc_norm": ("batch", "layer", "none"),
}
_AT_LEAST_ONE = (
    "n_patches",
    "latent_dim",
    "n_points",
    "n_input_points",
    "epochs",
    "batch_size",
    "image_size",
    "resnet_width",
)
_NOT_NEGATIVE = (
    "steps",
    "warmup_steps",
    "train_points",
    "bn_recalibration",
    "encoder_pool_dim",
    "warped_renders",
    "mixed_renders",
)


# What each field's annotation asks for, in words (the type check runs before any value is compared).
_KIND_WORDS = {
    bool: "True or False",
    int: "a whole number",
    float: "a number",
    str: "a string",
    tuple[int, ...]: "a tuple of whole numbers, e.g. (256, 128)",
}


def _is_a(value, kind) -> bool:
    """Whether ``value`` is of the field type ``kind``: a bool is not a number here, an int is a float."""
    if kind is bool:
        return isinstance(value, bool)
    if isinstance(value, bool):
        return False
    if kind is int:
        return isinstance(value, numbers.Integral)
    if kind is float:
        return isinstance(value, numbers.Real)
    if kind is str:
        return isinstance(value, str)
    return isinstance(value, tuple) and all(_is_a(v, int) for v in value)


class _Checked:
    """Each field group checks its own fields, then the groups it joins are checked (``__post_init__``); the choices
    and ranges come first, so the combinations read the fields as valid values (``decoder_widths[0]``)."""

    def __post_init__(self) -> None:
        self._check()

    def _check(self) -> None:
        names = {f.name for f in dataclasses.fields(self)}
        for name, kind in typing.get_type_hints(type(self)).items():
            if name in names and not _is_a(getattr(self, name), kind):
                raise ValueError(
                    f"{type(self).__name__}.{name} must be {_KIND_WORDS[kind]}, got {getattr(self, name)!r}"
                )
        for name in names & set(_CHOICES):
            value = getattr(self, name)
            if value not in _CHOICES[name]:
                raise ValueError(f"{type(self).__name__}.{name}={value!r}: expected one of {_CHOICES[name]}")
        for name in names & set(_AT_LEAST_ONE):
            if getattr(self, name) < 1:
                raise ValueError(f"{type(self).__name__}.{name} must be >= 1, got {getattr(self, name)}")
        for name in names & set(_NOT_NEGATIVE):
            if getattr(self, name) < 0:
                raise ValueError(f"{type(self).__name__}.{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True, kw_only=True)
class EncoderConfig(_Checked):
    """The encoder's fields: PointNet on point clouds or ResNet-18 on renders (its latent size is the decoder's)."""

    encoder: str = "pointnet"  # "pointnet" (auto-encoding) or "resnet18" (single view)
    encoder_widths: tuple[int, ...] = (64, 128)  # PointNet conv widths before the latent-sized conv
    encoder_pool_dim: int = 0  # PointNet features max-pooled (then Linear to the latent); 0: latent_dim
    encoder_batch_norm: bool = True  # batch-norm in the PointNet encoder (ResNet-18 always has its own)
    encoder_fc_norm: str = "batch"  # the PointNet's two FC layers: "batch" (as its point layers), "layer", "none"
    image_size: int = 224  # side of the square renders ResNet-18 reads, in pixels (224 in the paper)
    resnet_width: int = 64  # channels of ResNet-18's first stage (64 in the standard network)
    resnet_norm: str = "batch"  # ResNet-18's normalisation: "batch" (the standard network) or "group" (per image)


@dataclass(frozen=True, kw_only=True)
class DecoderConfig(_Checked):
    """The decoder's fields: what a single-view network takes over from an auto-encoder (``decoder_from``) must
    agree on every one of them."""

    model: str = "atlasnet"  # "atlasnet" or "points" (the Points baseline)
    template: str = "square"  # "square" (K patches), "sphere", or "mesh" (a reference shape, e.g. a human)
    template_mesh: str = ""  # for template="mesh": a mesh file, or "human" for the reference anny body
    template_residual: bool = False  # sphere / mesh: the decoder outputs a displacement added to the template point
    n_patches: int = 25  # K, the number of square patches (1 for the sphere and mesh templates)
    latent_dim: int = 1024  # L, the size of the latent code the encoder gives and the decoder reads
    latent_injection: str = "concat"  # "concat" [uv, z] as the paper, or "add" z after layer 1 as the official code
    decoder_widths: tuple[int, ...] = (1026, 513, 256)  # hidden widths of each patch MLP
    batch_norm: bool = True  # batch-norm in the decoder (the patch MLPs; the Points baseline's FC layers)
    activation: str = "relu"  # the patch MLPs' hidden activation: "relu", "softplus" or "tanh"
    output_activation: str = "tanh"  # "tanh" or "none"
    baseline_widths: tuple[int, ...] = (1024, 512, 256)  # Points baseline FC widths before the N x 3 output
    predict_normals: bool = False  # Points baseline + normals (N x 6 output)

    def _check(self) -> None:
        super()._check()
        name = type(self).__name__
        if not self.decoder_widths:
            raise ValueError(f"{name}.decoder_widths must name at least one hidden layer")
        if self.template in ("sphere", "mesh") and self.n_patches != 1:
            raise ValueError(f"{name}: the {self.template} template has one patch, got n_patches={self.n_patches}")
        if (self.template == "mesh") != bool(self.template_mesh):
            raise ValueError(
                f"{name}: template='mesh' and template_mesh go together (a mesh file or "
                f"'human'); got template={self.template!r}, template_mesh={self.template_mesh!r}"
            )
        if self.template_residual and self.template == "square":
            raise ValueError(
                f"{name}: template_residual adds the output to a 3-D template point; the square "
                "patches are 2-D (use template='sphere' or 'mesh')"
            )
        if self.latent_injection == "add" and self.decoder_widths[0] != self.latent_dim:
            raise ValueError(
                f"{name}: latent_injection='add' adds the latent to layer 1, so "
                f"decoder_widths[0] must equal latent_dim ({self.decoder_widths[0]} != {self.latent_dim})"
            )


@dataclass(frozen=True, kw_only=True)
class NetworkConfig(EncoderConfig, DecoderConfig):
    """What a checkpoint needs to rebuild the network: the encoder's and the decoder's fields, and the number of
    points it generates (the Points baseline's output size; AtlasNet's default sampling)."""

    # points generated per shape, split evenly over the patches: the evaluation grid and the meshing default, and the
    # Points baseline's output size (a training step generates train_points of them when that is set)
    n_points: int = 2500

    def _check(self) -> None:
        super()._check()
        if self.n_points < self.n_patches:
            raise ValueError(
                f"{type(self).__name__}: n_points={self.n_points} is fewer than n_patches={self.n_patches}"
            )


@dataclass(frozen=True, kw_only=True)
class TrainingConfig(_Checked):
    """How a network is trained: data sampling, schedule, augmentation, precision, the single-view variants."""

    n_input_points: int = 2500  # points fed to the encoder
    latent_noise: float = 0.0  # std of Gaussian noise added to the code the decoder reads at training (0: none)
    epochs: int = 150  # length of the run in epochs, when ``steps`` is 0
    steps: int = 0  # optimiser steps of the run; 0: epochs x batches per epoch. Set, it overrides epochs
    batch_size: int = 32  # shapes per training batch
    lr: float = 1e-3  # Adam's learning rate before its schedule lowers it (after the warm-up, if any)
    lr_schedule: str = "multistep"  # "multistep" (lr / 10 at each of lr_steps, in epochs) or "cosine"
    lr_steps: tuple[int, ...] = (120, 140, 145)  # multistep: lr divided by 10 at each epoch listed
    warmup_steps: int = 0  # cosine: linear warm-up over this many steps (at most a fifth of the run), then cosine
    lr_final: float = 0.01  # cosine: the last step's lr, as a fraction of lr
    weight_decay: float = 0.0  # Adam's L2 penalty
    train_points: int = 0  # at most this many points per shape at training (input, target, generated); 0: no cap
    # The precision training asks for ($ATLASNET_PRECISION overrides it): "fp32"; "bf16", the networks under
    # torch.autocast(bfloat16), Chamfer and loss in float32; "auto", bf16 only where the hardware computes it natively.
    precision: str = "fp32"
    anisotropic_scaling: bool = False  # official augmentation of training shapes: per-axis scale in [0.75, 1.25]
    random_flips: bool = False  # official augmentation: X and Z each mirrored with probability 1/2
    random_warp: float = 0.0  # not official: a smooth random deformation of this RMS amplitude (0 = off)
    image_augmentation: bool = False  # not official: zoom, shift, colour permutation of renders (single view)
    # Not official: the probability that a training item is two same-category shapes cut and joined (ShapeDataset._mix).
    shape_mixing: float = 0.0
    # Shape mixing only in this first fraction of the steps; the rest draw the real shapes, so the last steps, at a
    # small learning rate, fit the training shapes themselves (as detectors switch mosaic off for their last epochs).
    mixing_until: float = 1.0
    # Not official, single view: this many smoothly warped variants of each training shape, each rendered once and
    # cached; variant_share of the training items are a variant (its warped points, its render): data/warped_renders.py.
    warped_renders: int = 0
    warped_amplitude: float = 0.05  # their warps' RMS displacement (the normalised shapes fit in the unit ball)
    # Not official, single view: this many mixed variants of each training shape (cut by an axis-aligned plane and
    # joined to another same-category shape's other side, as shape_mixing does with points), rendered once and
    # cached; drawn, with the warped ones, for the variant_share of items. data/warped_renders.py.
    mixed_renders: int = 0
    variant_share: float = 0.5  # the fraction of training items that are one of those variants (the rest: real)
    # "Precise BN": after the last step, re-estimate every trained batch-norm's statistics as plain means over this
    # many training batches at the final weights; 0 keeps the running averages (momentum 0.1: ~ the last 10 batches).
    bn_recalibration: int = 0
    # Single view from an auto-encoder (decoder_from): "chamfer" trains the image encoder through the frozen decoder
    # (the paper's "Implementation details"); "latent" regresses, by mean squared error, the code the auto-encoder's
    # frozen PointNet gives each training shape, so the image codes aim at the auto-encoder's latent manifold.
    svr_loss: str = "chamfer"
    seed: int = 0  # every source of randomness of a training run derives from it

    def _check(self) -> None:
        super()._check()
        name = type(self).__name__
        if self.lr <= 0:
            raise ValueError(f"{name}.lr must be positive, got {self.lr}")
        if not 0 <= self.lr_final <= 1:
            raise ValueError(f"{name}.lr_final is a fraction of lr in [0, 1], got {self.lr_final}")
        if self.latent_noise < 0:
            raise ValueError(f"{name}.latent_noise is a standard deviation, >= 0; got {self.latent_noise}")
        if self.random_warp < 0:
            raise ValueError(f"{name}.random_warp is an amplitude, >= 0; got {self.random_warp}")
        if not 0 <= self.variant_share <= 1:
            raise ValueError(f"{name}.variant_share is a fraction in [0, 1], got {self.variant_share}")
        if not 0 <= self.shape_mixing <= 1:
            raise ValueError(f"{name}.shape_mixing is a probability in [0, 1], got {self.shape_mixing}")
        if not 0 < self.mixing_until <= 1:
            raise ValueError(f"{name}.mixing_until is a fraction of the steps in (0, 1], got {self.mixing_until}")
        if self.warped_amplitude <= 0:
            raise ValueError(f"{name}.warped_amplitude is an RMS displacement, > 0; got {self.warped_amplitude}")


@dataclass(frozen=True, kw_only=True)
class AtlasNetConfig(TrainingConfig, NetworkConfig):  # this order lists the network's fields first
    """One network and how it is trained: the fields of :class:`NetworkConfig` (what a checkpoint rebuilds) and of
    :class:`TrainingConfig` (how a run trains it), read flat (``cfg.n_patches``, ``cfg.lr``) and set flat
    (``preset("laptop", n_patches=5)``, ``--set n_patches=5``), keywords only. ``cfg.network`` and ``cfg.training``
    are the two parts as their own configs, ``cfg.decoder`` the decoder's fields within the network's (there is no
    ``cfg.encoder`` part: ``cfg.encoder`` is the field naming the encoder)."""

    def _check(self) -> None:
        super()._check()
        self._check_single_view()
        if self.train_points and self.train_points < self.n_patches:
            raise ValueError(
                f"AtlasNetConfig: train_points={self.train_points} is fewer than n_patches={self.n_patches}"
            )

    def _check_single_view(self) -> None:
        """What only an image encoder has (svr_loss, rendered variants, image augmentation), and what it cannot have:
        shape augmentation, which would change the target without changing the render."""
        if self.svr_loss == "latent" and (self.encoder != "resnet18" or self.model != "atlasnet"):
            raise ValueError(
                "AtlasNetConfig: svr_loss='latent' regresses an auto-encoder's codes from images: it "
                "needs "
                f"encoder='resnet18' and model='atlasnet' (got {self.encoder!r}, {self.model!r})"
            )
        if (self.warped_renders or self.mixed_renders) and self.encoder != "resnet18":
            raise ValueError(
                "AtlasNetConfig: warped_renders / mixed_renders make image/shape pairs, for "
                f"encoder='resnet18' (got {self.encoder!r}; an auto-encoder has random_warp and "
                "shape_mixing)"
            )
        if self.image_augmentation and self.encoder != "resnet18":
            raise ValueError(
                f"AtlasNetConfig: image_augmentation augments renders, for encoder='resnet18' (got {self.encoder!r})"
            )
        if self.encoder == "resnet18" and any(self.augmentation.values()):
            on = ", ".join(f"{k}={v}" for k, v in self.augmentation.items() if v)
            raise ValueError(
                f"AtlasNetConfig: shape augmentation ({on}) with the single-view encoder would change "
                "the target without changing the render; switch it off (e.g. an auto-encoder's config: "
                "cfg.replace(encoder='resnet18', **cfg.no_shape_augmentation))"
            )

    @property
    def network(self) -> NetworkConfig:
        """The fields that define the network (what a checkpoint needs to rebuild it)."""
        return _part(NetworkConfig, self)

    @property
    def decoder(self) -> DecoderConfig:
        """The decoder's fields."""
        return _part(DecoderConfig, self)

    @property
    def training(self) -> TrainingConfig:
        """The fields of how the network is trained."""
        return _part(TrainingConfig, self)

    @property
    def template_dim(self) -> int:
        """d, the dimension of a template sample: 2 for the square patches, 3 for the sphere and mesh templates."""
        return 2 if self.template == "square" else 3

    @property
    def points_per_patch(self) -> int:
        """Points per patch of the template grid (``n_points // n_patches``)."""
        return self.n_points // self.n_patches

    @property
    def augmentation(self) -> dict:
        """The dataset keyword arguments of the training-time augmentation."""
        return {
            "anisotropic_scaling": self.anisotropic_scaling,
            "random_flips": self.random_flips,
            "random_warp": self.random_warp,
            "shape_mixing": self.shape_mixing,
        }

    @property
    def no_shape_augmentation(self) -> dict:
        """The overrides that switch every shape augmentation off (single view from an auto-encoder's config)."""
        return {"anisotropic_scaling": False, "random_flips": False, "random_warp": 0.0, "shape_mixing": 0.0}

    @property
    def train_generated_points(self) -> int:
        """Points generated per shape at a training step: ``n_points``, capped by ``train_points`` when it is set."""
        return min(self.train_points, self.n_points) if self.train_points else self.n_points

    def replace(self, **overrides) -> AtlasNetConfig:
        """A checked copy with some fields changed; an unknown field name raises :class:`UnknownFields`.

        Asking for ``epochs`` without ``steps`` asks for an epoch-length run (``steps`` becomes 0), and asking for
        ``lr_steps`` without ``lr_schedule`` asks for the multistep schedule -- so ``--set epochs=20 --set
        lr_steps=15`` means what it says on a step-scheduled preset too. Lists (from JSON or the CLI) become tuples.
        """
        unknown = sorted(set(overrides) - set(field_names(self)))
        if unknown:
            raise UnknownFields(unknown)
        overrides = dict(overrides)
        if "epochs" in overrides and "steps" not in overrides:
            overrides["steps"] = 0
        if "lr_steps" in overrides and "lr_schedule" not in overrides:
            overrides["lr_schedule"] = "multistep"
        # Lists from JSON or the CLI become tuples so configs stay hashable and comparable.
        fixed = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
        return dataclasses.replace(self, **fixed)

    def to_dict(self) -> dict:
        """Every field by name (tuples as they are), the form a checkpoint saves; :meth:`from_dict` reads it back."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> AtlasNetConfig:
        """The config saved by :meth:`to_dict`, fields it lacks at their defaults; a field this version does not know
        (a file written by a newer one) raises :class:`UnknownFields` naming it."""
        unknown = sorted(set(data) - set(field_names(cls)))
        if unknown:
            raise UnknownFields(unknown)
        return cls().replace(**data)


class UnknownFields(ValueError):
    """The error for config fields this version of atlasnet_lib does not know: ``names`` lists them, the message
    also the valid ones. A ``ValueError``."""

    def __init__(self, names: list[str]):
        self.names = names
        super().__init__(
            f"unknown AtlasNetConfig field(s) {names}; valid fields: {sorted(field_names(AtlasNetConfig))}"
        )


def field_names(cls) -> tuple[str, ...]:
    """The field names of a config class (or of an instance): ``field_names(NetworkConfig)``."""
    return tuple(f.name for f in dataclasses.fields(cls))


def _part(cls, cfg):
    return cls(**{name: getattr(cfg, name) for name in field_names(cls)})


# The named configs, by name; :func:`preset` returns one, with overrides.
PRESETS: dict[str, AtlasNetConfig] = {
    "paper": AtlasNetConfig(),
    "official": AtlasNetConfig(
        latent_injection="add",
        decoder_widths=(1024, 512, 512, 512),
        output_activation="none",
    ),
    # What each setting does: the module docstring; why it was chosen: the recipe study (docs/recipe.md).
    "laptop": AtlasNetConfig(
        latent_dim=256,
        latent_injection="add",
        decoder_widths=(256, 128, 128),
        output_activation="none",
        encoder_widths=(64, 128),
        baseline_widths=(256, 256, 96),
        image_size=128,
        resnet_width=16,
        batch_norm=False,
        encoder_batch_norm=True,
        precision="auto",
        batch_size=8,
        train_points=1000,
        steps=8000,
        lr=1e-3,
        lr_schedule="cosine",
        warmup_steps=100,
        lr_final=0.01,
        epochs=120,
        lr_steps=(),
    ),
}


def preset(name: str, **overrides) -> AtlasNetConfig:
    """The preset ``name`` ("paper", "official" or "laptop"; see the module docstring), with ``overrides`` applied
    as :meth:`AtlasNetConfig.replace` does: ``preset("laptop", n_patches=5)``. An unknown name is a ``ValueError``."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; available: {sorted(PRESETS)}")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]
