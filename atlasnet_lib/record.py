"""What a network is and where it came from: one typed record on every network, filled the same way by every loader.

    model = an.pretrained("ae_25patches")
    model.record.name, model.record.checkpoint   # "ae_25patches", its .pt file
    model.record.data, model.record.categories   # the data spec it was trained on, its categories (None: all)
    model.record.frame                           # "objects" (+Y up, front -Z) or "humans" (+Y up, front +Z)
    model.record.precision                       # what it was trained with: "fp32", "bf16", "bf16, then fp32"
    model.record.training                        # how it was made (command, steps, CPU-minutes, figures) or the
                                                 # official code's options

A checkpoint carries it as plain types (``state["record"]``), so ``torch.load(..., weights_only=True)`` reads it;
one without it gets one made from its metadata on read (:func:`atlasnet_lib.checkpoints.network_record`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from .checks import InputError

__all__ = ["NetworkRecord", "FRAMES", "frame_of"]

# The frames the networks were trained in (atlasnet_lib.inputs): both +Y up; objects face -Z (ShapeNet's
# convention), bodies +Z (FAUST's).
FRAMES = ("objects", "humans")


@dataclass
class NetworkRecord:
    """A network's provenance. ``source``: "atlasnet_lib" (trained by this project) or "official" (the official
    AtlasNet code's ``network.pth``); ``training``: the training record (a shipped checkpoint's JSON beside it),
    or the official run's ``options.json``; every other field as the module docstring says."""

    name: str = ""
    checkpoint: str | None = None
    source: str = "atlasnet_lib"
    data: str | None = None
    categories: list[str] | None = None
    frame: str = "objects"
    precision: str | None = None
    training: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise InputError(f"a network record's frame must be one of {FRAMES}, got {self.frame!r}")
        if self.categories is not None and (
            isinstance(self.categories, str) or not all(isinstance(c, str) for c in self.categories)
        ):
            raise InputError(f"a network record's categories must be a list of names, got {self.categories!r}")
        for name in ("name", "source"):
            if not isinstance(getattr(self, name), str):
                raise InputError(f"a network record's {name} must be text, got {getattr(self, name)!r}")
        if not isinstance(self.training, dict):
            raise InputError(f"a network record's training record must be a mapping, got {self.training!r}")

    def to_dict(self) -> dict:
        """Plain types only (what a checkpoint stores)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> NetworkRecord:
        """The record of ``data``; keys this version does not know are left out (a newer checkpoint's)."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def frame_of(data: str | None, template_mesh: str = "") -> str:
    """The frame of a network trained on the data spec ``data`` (a human-body spec, or the reference human as
    template, means "humans")."""
    kind = (data or "").split(":")[0]
    return "humans" if kind in ("humans", "faust") or template_mesh == "human" else "objects"
