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
    """A network's provenance: what it is and where it came from, in plain types a checkpoint can store.

    Attributes:
        name: the network's name, e.g. ``"ae_25patches"``.
        checkpoint: the file it was loaded from (a ``.pt``, or the official code's ``network.pth``); None for a
            network built, not loaded.
        source: ``"atlasnet_lib"`` (trained by this project) or ``"official"`` (the official AtlasNet code's
            ``network.pth``).
        data: the data spec it was trained on, e.g. ``"objects"`` or ``"humans"`` (None: not recorded).
        categories: the category names it was trained on (None: all).
        frame: the frame it was trained in, one of :data:`FRAMES`: ``"objects"`` (+Y up, front -Z) or
            ``"humans"`` (+Y up, front +Z).
        precision: what it was trained with, e.g. ``"fp32"``, ``"bf16"``, ``"bf16, then fp32"`` (None: not
            recorded). Where it runs afterwards is decided by :mod:`atlasnet_lib.precision`, not by this.
        training: how it was made: the training record (a shipped checkpoint's JSON beside it: command, steps,
            CPU-minutes, figures), or the official run's ``options.json`` (its path and its options).

    Raises ``InputError`` on construction when ``frame`` is not one of :data:`FRAMES` or a field has the wrong type
    (``categories`` a text rather than a list of names, ``name``/``source`` not text, ``training`` not a mapping).
    """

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
        """The record as a dict of plain types: what a checkpoint stores under ``state["record"]``."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> NetworkRecord:
        """The record of ``data`` (a :meth:`to_dict` dict); keys this version does not know (a newer checkpoint's)
        are left out, so an older library still reads a newer checkpoint's record."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def frame_of(data: str | None, template_mesh: str = "") -> str:
    """The frame (``"objects"`` or ``"humans"``) of a network trained on the data spec ``data``: ``"humans"`` for a
    human-body spec (``humans``, ``faust``, with or without ``:DIR``) or the reference human as ``template_mesh``,
    else ``"objects"`` (None too)."""
    kind = (data or "").split(":")[0]
    return "humans" if kind in ("humans", "faust") or template_mesh == "human" else "objects"
