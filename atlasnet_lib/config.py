"""One config for every AtlasNet model here, with named presets.

``paper``    -- the CVPR 2018 paper: latent 1024 concatenated to the uv sample, decoder 1026-1026-513-256-3 with
                tanh output, 2500 training points, Adam lr 1e-3 for 150 epochs (steps at 120, 140, 145).
``official`` -- the official code's current master: the latent is added after the first layer, 1024-512-512-512-3,
                no output tanh (same sizes of input, output and latent as the paper).
``laptop``   -- sized by measurement (benchmarks/train_step.py) so the notebooks train in minutes on 2 CPU cores.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

__all__ = ["AtlasNetConfig", "PRESETS", "preset"]


@dataclass(frozen=True)
class AtlasNetConfig:
    # model
    model: str = "atlasnet"  # "atlasnet" or "points" (the Points baseline)
    encoder: str = "pointnet"  # "pointnet" (auto-encoding) or "resnet18" (single view)
    template: str = "square"  # "square" (K patches), "sphere", or "mesh" (a reference shape, e.g. a human)
    template_mesh: str = ""  # for template="mesh": a mesh file, or "human" for the reference anny body
    n_patches: int = 25
    latent_dim: int = 1024
    latent_injection: str = "concat"  # "concat" [uv, z] as the paper, or "add" z after layer 1 as the official code
    decoder_widths: tuple[int, ...] = (1026, 513, 256)  # hidden widths of each patch MLP
    batch_norm: bool = True
    activation: str = "relu"
    output_activation: str = "tanh"  # "tanh" or "none"
    encoder_widths: tuple[int, ...] = (64, 128)  # PointNet conv widths before the latent-sized conv
    baseline_widths: tuple[int, ...] = (1024, 512, 256)  # Points baseline FC widths before the N x 3 output
    predict_normals: bool = False  # Points baseline + normals (N x 6 output)
    n_points: int = 2500  # generated points per shape at training (split evenly over the patches)
    n_input_points: int = 2500  # points fed to the encoder
    image_size: int = 224
    resnet_width: int = 64  # channels of ResNet-18's first stage (64 in the standard network)
    # training
    epochs: int = 150
    batch_size: int = 32
    lr: float = 1e-3
    lr_steps: tuple[int, ...] = (120, 140, 145)  # lr divided by 10 at each
    seed: int = 0

    def __post_init__(self) -> None:
        checks = {
            "model": (self.model, ("atlasnet", "points")),
            "encoder": (self.encoder, ("pointnet", "resnet18")),
            "template": (self.template, ("square", "sphere", "mesh")),
            "latent_injection": (self.latent_injection, ("concat", "add")),
            "activation": (self.activation, ("relu", "softplus", "tanh")),
            "output_activation": (self.output_activation, ("tanh", "none")),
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
        if not self.decoder_widths:
            raise ValueError("AtlasNetConfig.decoder_widths must name at least one hidden layer")
        if self.latent_injection == "add" and self.decoder_widths[0] != self.latent_dim:
            raise ValueError(f"AtlasNetConfig: latent_injection='add' adds the latent to layer 1, so "
                             f"decoder_widths[0] must equal latent_dim ({self.decoder_widths[0]} != {self.latent_dim})")
        if self.n_points < self.n_patches:
            raise ValueError(f"AtlasNetConfig: n_points={self.n_points} is fewer than n_patches={self.n_patches}")
        if self.lr <= 0:
            raise ValueError(f"AtlasNetConfig.lr must be positive, got {self.lr}")

    @property
    def template_dim(self) -> int:
        return 2 if self.template == "square" else 3

    @property
    def points_per_patch(self) -> int:
        return self.n_points // self.n_patches

    def replace(self, **overrides) -> "AtlasNetConfig":
        """A copy with some fields changed; unknown field names are an error that lists the valid ones."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ValueError(f"unknown AtlasNetConfig field(s) {unknown}; valid fields: {sorted(names)}")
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
    # Sized by measurement on 2 cores so one checkpoint trains in <= 15 CPU-minutes on the CC0 set (README,
    # "Presets") and is <= 8 MB: latent 256, a quarter-width ResNet-18 on 128-pixel renders.
    "laptop": AtlasNetConfig(latent_dim=256, latent_injection="add", decoder_widths=(256, 128, 128),
                             output_activation="none", encoder_widths=(64, 128), baseline_widths=(256, 256, 96),
                             image_size=128, resnet_width=16, batch_size=16, epochs=120, lr=1e-3,
                             lr_steps=(90, 110)),
}


def preset(name: str, **overrides) -> AtlasNetConfig:
    """A named preset, optionally with fields overridden: ``preset("laptop", n_patches=5)``."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; available: {sorted(PRESETS)}")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]
