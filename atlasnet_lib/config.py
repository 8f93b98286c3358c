"""One config for every AtlasNet model here, with named presets.

``paper``    -- the CVPR 2018 paper: latent 1024 concatenated to the uv sample, decoder 1026-1026-513-256-3 with
                tanh output, 2500 training points, Adam lr 1e-3 for 150 epochs (steps at 120, 140, 145).
``official`` -- the official code's current master: the latent is added after the first layer, 1024-512-512-512-3,
                no output tanh (same sizes of input, output and latent as the paper).
``laptop``   -- what trains well on 2 CPU cores, chosen by the recipe study (``benchmarks/recipe.py``; the study and
                every figure behind each choice: ``docs/recipe.md``):

  * the official layout at a quarter of its width -- latent 256 added after layer 1 of 256-128-128-3 patch MLPs
    (1.4 M parameters for 25 patches), a quarter-width ResNet-18 on 128-pixel renders, the Points baseline's FC
    layers 256-256-96 -- small enough to train on 2 CPU cores;
  * no batch-norm in the decoder (``batch_norm=False``): the statistics of 8 shapes x 40 points per patch are noise,
    and without them the network fits its training shapes much further;
  * batch-norm in the PointNet encoder (``encoder_batch_norm=True``): on the whole training split it is the
    regulariser that narrows the train/test gap;
  * the precision follows the hardware (``precision="auto"``, :mod:`atlasnet_lib.precision`): bf16 autocast for the
    networks where the CPU or GPU computes bf16 natively (the output layer, the Chamfer loss and every metric stay
    float32; the same fit as float32 at a cheaper step), float32 everywhere else;
  * batch 8 x 1,000 points (``batch_size=8``, ``train_points=1000``): more steps per CPU-minute, which pays more than
    a larger batch;
  * 8,000 optimiser steps (``steps``) with 100 warm-up steps and a cosine decay to 1e-5: scheduled by steps, not
    epochs, so a small dataset gets many passes (``epochs`` / ``lr_steps`` apply only to a run that asks for epochs).

Augmentation is off in the preset: the object checkpoints switch on the official augmentations and two of ours
(``random_warp``, ``shape_mixing``), the single-view ones augment renders and add warped and mixed variants
(``image_augmentation``, ``warped_renders``, ``mixed_renders``), and the 2,250 anny bodies need none -- each command,
with the reason for each of its settings, is in ``scripts/train_checkpoints.py``.
"""

from __future__ import annotations

import dataclasses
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


class _Checked:
    """Each field group checks its own fields, then the groups it joins are checked (``__post_init__``); the choices
    and ranges come first, so the combinations read the fields as valid values (``decoder_widths[0]``)."""

    def __post_init__(self) -> None:
        self._check()

    def _check(self) -> None:
        names = {f.name for f in dataclasses.fields(self)}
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


@dataclass(frozen=True)
class EncoderConfig(_Checked):
    """The encoder's fields: PointNet on point clouds or ResNet-18 on renders (its latent size is the decoder's)."""

    encoder: str = "pointnet"  # "pointnet" (auto-encoding) or "resnet18" (single view)
    encoder_widths: tuple[int, ...] = (64, 128)  # PointNet conv widths before the latent-sized conv
    encoder_pool_dim: int = 0  # PointNet features max-pooled (then Linear to the latent); 0: latent_dim
    encoder_batch_norm: bool = True  # batch-norm in the PointNet encoder (ResNet-18 always has its own)
    encoder_fc_norm: str = "batch"  # the PointNet's two FC layers: "batch" (as its point layers), "layer", "none"
    image_size: int = 224
    resnet_width: int = 64  # channels of ResNet-18's first stage (64 in the standard network)
    resnet_norm: str = "batch"  # ResNet-18's normalisation: "batch" (the standard network) or "group" (per image)


@dataclass(frozen=True)
class DecoderConfig(_Checked):
    """The decoder's fields: what a single-view network takes over from an auto-encoder (``decoder_from``) must
    agree on every one of them."""

    model: str = "atlasnet"  # "atlasnet" or "points" (the Points baseline)
    template: str = "square"  # "square" (K patches), "sphere", or "mesh" (a reference shape, e.g. a human)
    template_mesh: str = ""  # for template="mesh": a mesh file, or "human" for the reference anny body
    template_residual: bool = False  # sphere / mesh: the decoder outputs a displacement added to the template point
    n_patches: int = 25
    latent_dim: int = 1024
    latent_injection: str = "concat"  # "concat" [uv, z] as the paper, or "add" z after layer 1 as the official code
    decoder_widths: tuple[int, ...] = (1026, 513, 256)  # hidden widths of each patch MLP
    batch_norm: bool = True  # batch-norm in the decoder (the patch MLPs; the Points baseline's FC layers)
    activation: str = "relu"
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


@dataclass(frozen=True)
class NetworkConfig(EncoderConfig, DecoderConfig):
    """What a checkpoint needs to rebuild the network: the encoder's and the decoder's fields, and the number of
    points it generates (the Points baseline's output size; AtlasNet's default sampling)."""

    n_points: int = 2500  # generated points per shape at training (split evenly over the patches)

    def _check(self) -> None:
        super()._check()
        if self.n_points < self.n_patches:
            raise ValueError(
                f"{type(self).__name__}: n_points={self.n_points} is fewer than n_patches={self.n_patches}"
            )


@dataclass(frozen=True)
class TrainingConfig(_Checked):
    """How a network is trained: data sampling, schedule, augmentation, precision, the single-view variants."""

    n_input_points: int = 2500  # points fed to the encoder
    latent_noise: float = 0.0  # std of Gaussian noise added to the code the decoder reads at training (0: none)
    epochs: int = 150
    steps: int = 0  # optimiser steps of the run; 0: epochs x batches per epoch. Set, it overrides epochs
    batch_size: int = 32
    lr: float = 1e-3
    lr_schedule: str = "multistep"  # "multistep" (lr / 10 at each of lr_steps, in epochs) or "cosine"
    lr_steps: tuple[int, ...] = (120, 140, 145)  # multistep: lr divided by 10 at each epoch listed
    warmup_steps: int = 0  # cosine: linear warm-up over this many steps (at most a fifth of the run), then cosine
    lr_final: float = 0.01  # cosine: the last step's lr, as a fraction of lr
    weight_decay: float = 0.0  # Adam's L2 penalty
    train_points: int = 0  # at most this many points per shape at training (input, target, generated); 0: no cap
    # "bf16": networks under torch.autocast(bfloat16), Chamfer and loss stay float32; "auto": bf16 only where the
    # hardware computes it natively (atlasnet_lib.precision). Training's default; $ATLASNET_PRECISION overrides it.
    precision: str = "fp32"
    anisotropic_scaling: bool = False  # official augmentation of training shapes: per-axis scale in [0.75, 1.25]
    random_flips: bool = False  # official augmentation: X and Z each mirrored with probability 1/2
    random_warp: float = 0.0  # not official: a smooth random deformation of this RMS amplitude (0 = off)
    image_augmentation: bool = False  # not official: zoom, shift, colour permutation of renders (single view)
    shape_mixing: float = 0.0  # not official: probability that a training item is two same-category shapes cut
    # and joined (ShapeDataset._mix)
    # shape mixing only in this first fraction of the steps; the epochs after it draw the real shapes (as detectors
    # switch mosaic augmentation off for their last epochs): the mixed shapes help the test shapes, and the last
    # steps, at a small learning rate, then fit the training shapes themselves
    mixing_until: float = 1.0
    # Not official, single view: this many smoothly warped variants of each training shape, each rendered once and
    # cached; half of the training items are a variant (its warped points, its render). data/warped_renders.py.
    warped_renders: int = 0
    warped_amplitude: float = 0.05  # their warps' RMS displacement (the normalised shapes fit in the unit ball)
    # Not official, single view: this many mixed variants of each training shape (cut by an axis-aligned plane and
    # joined to another same-category shape's other side, as shape_mixing does with points), rendered once and
    # cached; drawn, with the warped ones, for half of the training items. data/warped_renders.py.
    mixed_renders: int = 0
    variant_share: float = 0.5  # the fraction of training items that are one of those variants (the rest: real)
    # After the last step, re-estimate every trained batch-norm's statistics as plain means over this many training
    # batches at the final weights ("precise BN"); 0 keeps the running averages. With batch 8 the running averages
    # (momentum 0.1) remember ~10 batches, noise that shows at test time (the one-patch humans use 300: docs/recipe.md).
    bn_recalibration: int = 0
    # Single view from an auto-encoder (decoder_from): "chamfer" trains the image encoder through the frozen decoder
    # (the paper's "Implementation details"); "latent" regresses the auto-encoder's own code of each
    # training shape (its PointNet, frozen) by mean squared error, so the image codes aim at the auto-encoder's
    # latent manifold. On the CC0 objects it does no better than "chamfer": the 98 training shapes, not the loss,
    # limit single view here (docs/recipe.md).
    svr_loss: str = "chamfer"
    seed: int = 0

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


@dataclass(frozen=True)
class AtlasNetConfig(NetworkConfig, TrainingConfig):
    """One network and how it is trained: the fields of :class:`NetworkConfig` (what a checkpoint rebuilds) and of
    :class:`TrainingConfig` (how a run trains it), read flat (``cfg.n_patches``, ``cfg.lr``) and set flat
    (``preset("laptop", n_patches=5)``, ``--set n_patches=5``); ``cfg.network`` and ``cfg.training`` are the two
    parts."""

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
        return 2 if self.template == "square" else 3

    @property
    def points_per_patch(self) -> int:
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
        return min(self.train_points, self.n_points) if self.train_points else self.n_points

    def replace(self, **overrides) -> AtlasNetConfig:
        """A copy with some fields changed; unknown field names are an error that lists the valid ones.

        Asking for ``epochs`` without ``steps`` asks for an epoch-length run (``steps`` becomes 0), and asking for
        ``lr_steps`` without ``lr_schedule`` asks for the multistep schedule -- so ``--set epochs=20 --set
        lr_steps=15`` means what it says on a step-scheduled preset too.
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
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> AtlasNetConfig:
        """The config saved as ``to_dict()``; a field this version does not know (a file written by a newer one)
        raises :class:`UnknownFields` naming it."""
        unknown = sorted(set(data) - set(field_names(cls)))
        if unknown:
            raise UnknownFields(unknown)
        return cls().replace(**data)


class UnknownFields(ValueError):
    """Config fields this version of atlasnet_lib does not know (``names``)."""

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


PRESETS: dict[str, AtlasNetConfig] = {
    "paper": AtlasNetConfig(),
    "official": AtlasNetConfig(
        latent_injection="add",
        decoder_widths=(1024, 512, 512, 512),
        output_activation="none",
    ),
    # Chosen by the recipe study (docs/recipe.md): see the module docstring.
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
    """A named preset, optionally with fields overridden: ``preset("laptop", n_patches=5)``."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; available: {sorted(PRESETS)}")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]
