"""One config for every AtlasNet model here, with named presets.

``paper``    -- the CVPR 2018 paper: latent 1024 concatenated to the uv sample, decoder 1026-1026-513-256-3 with
                tanh output, 2500 training points, Adam lr 1e-3 for 150 epochs (steps at 120, 140, 145).
``official`` -- the official code's current master: the latent is added after the first layer, 1024-512-512-512-3,
                no output tanh (same sizes of input, output and latent as the paper).
``laptop``   -- what trains well on 2 CPU cores, chosen by the recipe study (``benchmarks/recipe.py``, its rows and
                curves in ``benchmarks/recipe.json`` / ``recipe.png``; Chamfer x 10^3, 2,500 regular-grid points):

  * the network: latent 256 added after layer 1 of 256-128-128-3 patch MLPs (1.5 M parameters for 25 patches,
    5.7 MB), a quarter-width ResNet-18 on 128-pixel renders for single view;
  * **no batch-norm in the decoder**: over-fitting 8 shapes for 1,500 steps reaches 1.79 without it against 3.30
    with it (the paper's decoder); the batch statistics of 8 shapes x 40 points per patch are noise;
  * **batch-norm in the encoder**: on the whole 98-shape training split it is the regulariser that matters
    (3,000 steps: test 5.17 with it, 6.00 without; without it the 8 shapes over-fit further, 0.79);
  * **bf16 autocast** for the MLPs (AMX: the step takes ~55 % of the float32 time), with the output layer, the
    Chamfer loss and every metric in float32 -- same fit as float32 (8 shapes: 3.28 vs 3.30);
  * **batch 8 x 1,000 points** per step: per CPU-minute this beats batch 16 (3,000 steps: test 5.93 at 6.6 CPU-min
    for batch 16, 6.00 at 3.5 for batch 8), and a run is **8,000 optimiser steps** (about 650 passes over the CC0
    training split -- schedule by steps, not epochs, so a small dataset gets many passes), Adam 1e-3 with 100
    warm-up steps and a cosine decay to 1e-5;
  * weight decay hurts (1e-5: test 6.50 vs 6.00); the official augmentations (``anisotropic_scaling``,
    ``random_flips``) help the 98 objects (5.40 and 5.47 vs 6.00) and are switched on for them by the checkpoint
    commands (scripts/train_checkpoints.py), not here: the 2,250 anny bodies need none, single view cannot use them.
    Two augmentations of ours do the same for the objects at 8,000 steps (test 4.54 with the official ones alone):
    a smooth random warp (``random_warp=0.05``: 4.29) and same-category shape mixing (``shape_mixing=0.5``: 4.36).
    The gap they attack is the encoder's: refining a test shape's latent code alone, through the same decoder,
    brings 4.6 down to 2.0 (benchmarks/refine.py), so the decoder can draw the test shapes; the encoder, trained on
    98 shapes, does not find their codes. More training shapes -- even synthetic ones -- are the lever. With them
    the test curve falls for longer: the batch-norm recipe's 25 patches measured test 4.08 at 12,000 steps and
    3.87 at 18,000 (~24 CPU-minutes; ae_25patches_bn).
  * single view (scripts/train_checkpoints.py) adds, to the renders' augmentation (``image_augmentation``), 16
    warped and 16 mixed variants of each training shape with their own renders (``warped_renders=16``,
    ``mixed_renders=16``): through the frozen decoder of ae_25patches_bn, test 8.10 with both kinds,
    9.44 with the warped ones alone (seed 1 of the same command: 9.18 -- on 26 test shapes two seeds land ~1 apart).
    Ten runs of that command over seeds, CPUs and decoders measured 7.97 to 10.43 (benchmarks/svr_spread.py): six
    test shapes whose single view misleads the encoder carry 47 % of the mean. A decoder trained with noise on its
    codes (3 seeds: mean 9.04 against 9.40), noise on the image encoder's code (8.81), the codes of three encoders
    averaged (8.2-8.8) and test-time augmentation (+-0.2) all stay inside that spread.
  * the preset keeps the official batch-norm in the PointNet's two FC layers (``encoder_fc_norm="batch"``), and
    the Points baseline keeps it (layer norm there: test 5.82 against 4.99 at 18,000 steps). The AtlasNet object
    auto-encoders' checkpoint commands override three fields: those FC layers see one vector per shape, so their
    batch statistics come from 8 shapes, and layer norm there helps (``encoder_fc_norm="layer"``; 18,000 steps:
    test 3.70, train 2.37 against 3.87 / 2.71); 500 points a step (``train_points=500``) cost ~55 % of 1,000, so
    29,000 steps fit in 30 CPU-minutes; and shape mixing only for the first 62.5 % of the steps
    (``mixing_until=0.625``) lets the last epochs fit the real shapes. 25 patches: test 3.43, train 1.97 in 27
    CPU-minutes (mixing throughout: 3.52 / 2.10; never: 3.93 / 1.80). Single view through that decoder measured
    9.74 on the AMD host, where the batch-norm decoder's shipped command measured 9.78 (8.10 on the Intel host it
    was trained on): the seed and the CPU move single view's figure more than the decoder does.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

__all__ = ["AtlasNetConfig", "PRESETS", "preset"]


@dataclass(frozen=True)
class AtlasNetConfig:
    # model
    model: str = "atlasnet"  # "atlasnet" or "points" (the Points baseline)
    encoder: str = "pointnet"  # "pointnet" (auto-encoding) or "resnet18" (single view)
    template: str = "square"  # "square" (K patches), "sphere", or "mesh" (a reference shape, e.g. a human)
    template_mesh: str = ""  # for template="mesh": a mesh file, or "human" for the reference anny body
    template_residual: bool = False  # sphere / mesh: the decoder outputs a displacement added to the template point
    n_patches: int = 25
    latent_dim: int = 1024
    latent_injection: str = "concat"  # "concat" [uv, z] as the paper, or "add" z after layer 1 as the official code
    decoder_widths: tuple[int, ...] = (1026, 513, 256)  # hidden widths of each patch MLP
    batch_norm: bool = True  # batch-norm in the decoder (the patch MLPs; the Points baseline's FC layers)
    encoder_batch_norm: bool = True  # batch-norm in the PointNet encoder (ResNet-18 always has its own)
    encoder_fc_norm: str = "batch"  # the PointNet's two FC layers: "batch" (as its point layers), "layer", "none"
    latent_noise: float = 0.0  # std of Gaussian noise added to the code the decoder reads at training (0: none)
    activation: str = "relu"
    output_activation: str = "tanh"  # "tanh" or "none"
    encoder_widths: tuple[int, ...] = (64, 128)  # PointNet conv widths before the latent-sized conv
    encoder_pool_dim: int = 0  # PointNet features max-pooled (then Linear to the latent); 0: latent_dim
    baseline_widths: tuple[int, ...] = (1024, 512, 256)  # Points baseline FC widths before the N x 3 output
    predict_normals: bool = False  # Points baseline + normals (N x 6 output)
    n_points: int = 2500  # generated points per shape at training (split evenly over the patches)
    n_input_points: int = 2500  # points fed to the encoder
    image_size: int = 224
    resnet_width: int = 64  # channels of ResNet-18's first stage (64 in the standard network)
    resnet_norm: str = "batch"  # ResNet-18's normalisation: "batch" (the standard network) or "group" (per image)
    # training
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
    precision: str = "fp32"  # "bf16": networks under torch.autocast(bfloat16); Chamfer and loss stay float32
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
    # (momentum 0.1) remember ~10 batches, noise that shows at test time (a 20,000-step reference human: test CD
    # 8.57 x10^4 with the running averages, 7.98 re-estimated over 300 batches).
    bn_recalibration: int = 0
    # Single view from an auto-encoder (decoder_from): "chamfer" trains the image encoder through the frozen decoder
    # (the paper's "Implementation details"); "latent" regresses the auto-encoder's own code of each
    # training shape (its PointNet, frozen) by mean squared error, so the image codes aim at the auto-encoder's
    # latent manifold. Measured on the CC0 objects (8,000 steps): test CD 13.39 x10^3 against 13.51 for "chamfer",
    # no real difference -- the 98 training shapes, not the loss, limit single view here (benchmarks/recipe.py).
    svr_loss: str = "chamfer"
    seed: int = 0

    def __post_init__(self) -> None:
        checks = {
            "model": (self.model, ("atlasnet", "points")),
            "encoder": (self.encoder, ("pointnet", "resnet18")),
            "template": (self.template, ("square", "sphere", "mesh")),
            "latent_injection": (self.latent_injection, ("concat", "add")),
            "activation": (self.activation, ("relu", "softplus", "tanh")),
            "output_activation": (self.output_activation, ("tanh", "none")),
            "lr_schedule": (self.lr_schedule, ("multistep", "cosine")),
            "precision": (self.precision, ("fp32", "bf16")),
            "svr_loss": (self.svr_loss, ("chamfer", "latent")),
            "resnet_norm": (self.resnet_norm, ("batch", "group")),
        }
        for name, (value, allowed) in checks.items():
            if value not in allowed:
                raise ValueError(f"AtlasNetConfig.{name}={value!r}: expected one of {allowed}")
        for name in ("n_patches", "latent_dim", "n_points", "n_input_points", "epochs", "batch_size", "image_size",
                     "resnet_width"):
            if getattr(self, name) < 1:
                raise ValueError(f"AtlasNetConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.template in ("sphere", "mesh") and self.n_patches != 1:
            raise ValueError(f"AtlasNetConfig: the {self.template} template has one patch, got "
                             f"n_patches={self.n_patches}")
        if (self.template == "mesh") != bool(self.template_mesh):
            raise ValueError("AtlasNetConfig: template='mesh' and template_mesh go together (a mesh file or "
                             f"'human'); got template={self.template!r}, template_mesh={self.template_mesh!r}")
        if self.template_residual and self.template == "square":
            raise ValueError("AtlasNetConfig: template_residual adds the output to a 3-D template point; the square "
                             "patches are 2-D (use template='sphere' or 'mesh')")
        if not self.decoder_widths:
            raise ValueError("AtlasNetConfig.decoder_widths must name at least one hidden layer")
        if self.latent_injection == "add" and self.decoder_widths[0] != self.latent_dim:
            raise ValueError(f"AtlasNetConfig: latent_injection='add' adds the latent to layer 1, so "
                             f"decoder_widths[0] must equal latent_dim ({self.decoder_widths[0]} != {self.latent_dim})")
        if self.n_points < self.n_patches:
            raise ValueError(f"AtlasNetConfig: n_points={self.n_points} is fewer than n_patches={self.n_patches}")
        if self.lr <= 0:
            raise ValueError(f"AtlasNetConfig.lr must be positive, got {self.lr}")
        for name in ("steps", "warmup_steps", "train_points", "bn_recalibration", "encoder_pool_dim",
                     "warped_renders", "mixed_renders"):
            if getattr(self, name) < 0:
                raise ValueError(f"AtlasNetConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.lr_final <= 1:
            raise ValueError(f"AtlasNetConfig.lr_final is a fraction of lr in [0, 1], got {self.lr_final}")
        if self.train_points and self.train_points < self.n_patches:
            raise ValueError(f"AtlasNetConfig: train_points={self.train_points} is fewer than n_patches={self.n_patches}")
        if self.svr_loss == "latent" and (self.encoder != "resnet18" or self.model != "atlasnet"):
            raise ValueError("AtlasNetConfig: svr_loss='latent' regresses an auto-encoder's codes from images: it needs "
                             f"encoder='resnet18' and model='atlasnet' (got {self.encoder!r}, {self.model!r})")
        if self.latent_noise < 0:
            raise ValueError(f"AtlasNetConfig.latent_noise is a standard deviation, >= 0; got {self.latent_noise}")
        if self.random_warp < 0:
            raise ValueError(f"AtlasNetConfig.random_warp is an amplitude, >= 0; got {self.random_warp}")
        if self.encoder_fc_norm not in ("batch", "layer", "none"):
            raise ValueError(f"AtlasNetConfig.encoder_fc_norm must be 'batch', 'layer' or 'none', got "
                             f"{self.encoder_fc_norm!r}")
        if not 0 <= self.variant_share <= 1:
            raise ValueError(f"AtlasNetConfig.variant_share is a fraction in [0, 1], got {self.variant_share}")
        if not 0 <= self.shape_mixing <= 1:
            raise ValueError(f"AtlasNetConfig.shape_mixing is a probability in [0, 1], got {self.shape_mixing}")
        if not 0 < self.mixing_until <= 1:
            raise ValueError(f"AtlasNetConfig.mixing_until is a fraction of the steps in (0, 1], got {self.mixing_until}")
        if self.warped_amplitude <= 0:
            raise ValueError(f"AtlasNetConfig.warped_amplitude is an RMS displacement, > 0; got {self.warped_amplitude}")
        if (self.warped_renders or self.mixed_renders) and self.encoder != "resnet18":
            raise ValueError("AtlasNetConfig: warped_renders / mixed_renders make image/shape pairs, for "
                             f"encoder='resnet18' (got {self.encoder!r}; an auto-encoder has random_warp and "
                             "shape_mixing)")
        if self.image_augmentation and self.encoder != "resnet18":
            raise ValueError("AtlasNetConfig: image_augmentation augments renders, for encoder='resnet18' (got "
                             f"{self.encoder!r})")
        if self.encoder == "resnet18" and any(self.augmentation.values()):
            on = ", ".join(f"{k}={v}" for k, v in self.augmentation.items() if v)
            raise ValueError(f"AtlasNetConfig: shape augmentation ({on}) with the single-view encoder would change "
                             "the target without changing the render; switch it off (e.g. an auto-encoder's config: "
                             "cfg.replace(encoder='resnet18', **cfg.no_shape_augmentation))")

    @property
    def template_dim(self) -> int:
        return 2 if self.template == "square" else 3

    @property
    def points_per_patch(self) -> int:
        return self.n_points // self.n_patches

    @property
    def augmentation(self) -> dict:
        """The dataset keyword arguments of the training-time augmentation."""
        return {"anisotropic_scaling": self.anisotropic_scaling, "random_flips": self.random_flips,
                "random_warp": self.random_warp, "shape_mixing": self.shape_mixing}

    @property
    def no_shape_augmentation(self) -> dict:
        """The overrides that switch every shape augmentation off (single view from an auto-encoder's config)."""
        return {"anisotropic_scaling": False, "random_flips": False, "random_warp": 0.0, "shape_mixing": 0.0}

    @property
    def train_generated_points(self) -> int:
        return min(self.train_points, self.n_points) if self.train_points else self.n_points

    def replace(self, **overrides) -> "AtlasNetConfig":
        """A copy with some fields changed; unknown field names are an error that lists the valid ones.

        Asking for ``epochs`` without ``steps`` asks for an epoch-length run (``steps`` becomes 0), and asking for
        ``lr_steps`` without ``lr_schedule`` asks for the multistep schedule -- so ``--set epochs=20 --set
        lr_steps=15`` means what it says on a step-scheduled preset too.
        """
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ValueError(f"unknown AtlasNetConfig field(s) {unknown}; valid fields: {sorted(names)}")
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
    def from_dict(cls, data: dict) -> "AtlasNetConfig":
        return cls().replace(**data)


PRESETS: dict[str, AtlasNetConfig] = {
    "paper": AtlasNetConfig(),
    "official": AtlasNetConfig(latent_injection="add", decoder_widths=(1024, 512, 512, 512),
                               output_activation="none"),
    # Chosen by the recipe study (benchmarks/recipe.py, recipe.png): see the module docstring.
    "laptop": AtlasNetConfig(latent_dim=256, latent_injection="add", decoder_widths=(256, 128, 128),
                             output_activation="none", encoder_widths=(64, 128), baseline_widths=(256, 256, 96),
                             image_size=128, resnet_width=16, batch_norm=False, encoder_batch_norm=True,
                             precision="bf16", batch_size=8, train_points=1000, steps=8000, lr=1e-3,
                             lr_schedule="cosine", warmup_steps=100, lr_final=0.01, epochs=120, lr_steps=()),
}


def preset(name: str, **overrides) -> AtlasNetConfig:
    """A named preset, optionally with fields overridden: ``preset("laptop", n_patches=5)``."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; available: {sorted(PRESETS)}")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]
