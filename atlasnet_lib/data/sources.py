"""A dataset from a data spec, the ``--data`` of the command line:

objects          the CC0 set, cached in AtlasNet's layout (built on first use)
humans           anny bodies
shapenet:DIR     AtlasNet's data folder (ShapeNetV1PointCloud / ShapeNetV1Renderings)
faust:DIR        the FAUST folder with training/registrations
folder:DIR       any folder of meshes, one sub-folder per category

from atlasnet_lib.data import open_dataset
test = open_dataset("objects", "test", cfg, ["chair", "car"])
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..checks import InputError
from . import dataset, humans, objects, warped_renders

if TYPE_CHECKING:
    from ..config import AtlasNetConfig

SOURCES = ("objects", "humans", "shapenet:DIR", "faust:DIR", "folder:DIR")


class DataSpecError(InputError):
    """A data spec that names no source, or a folder that is not there."""


def open_dataset(
    spec: str,
    split: str,
    cfg: AtlasNetConfig,
    categories: list[str] | None = None,
    augment: bool = False,
    with_normals: bool | None = None,
    with_images: bool | None = None,
):
    """The ``split`` of the data named by ``spec`` (see the module docstring), sampled as ``cfg`` says.

    Args:
        spec: ``objects``, ``humans``, ``shapenet:DIR``, ``faust:DIR`` or ``folder:DIR``.
        split: ``"train"`` or ``"test"``.
        cfg: the config: ``n_input_points`` and ``seed``, and with ``augment`` its augmentation.
        categories: only these categories (objects, shapenet, folder; default: all).
        augment: a training set, with the config's augmentation (anisotropic scaling, flips, warps, mixing; warped
            and mixed renders for single view) and only what the network reads in its items. False: an evaluation
            set, carrying everything the source has.
        with_normals: with ``augment``, whether items carry normals (default: the config predicts normals).
        with_images: with ``augment``, whether items carry renders (default: the config's encoder reads images).

    Returns:
        A :class:`~atlasnet_lib.data.dataset.ShapeDataset` (a ``VariantRenders`` wrapping one for single view
        with warped or mixed renders). ``DataSpecError`` for an unknown source, a missing folder, a split other
        than train / test, or categories that are not a list of names, select no shape, or are given for bodies.
    """
    if augment and (cfg.warped_renders or cfg.mixed_renders):  # single view: the training set, wrapped in its variants
        plain = open_dataset(
            spec, split, cfg.replace(warped_renders=0, mixed_renders=0), categories, augment, with_normals, with_images
        )
        return warped_renders.VariantRenders(
            plain, cfg.warped_renders, cfg.mixed_renders, cfg.warped_amplitude, cfg.variant_share
        )
    if split not in ("train", "test"):
        raise DataSpecError(f"split is 'train' or 'test', got {split!r}")
    if isinstance(categories, str) or (categories is not None and not all(isinstance(c, str) for c in categories)):
        raise DataSpecError(f"categories is a list of names, e.g. ['chair'], got {categories!r}")
    kind, _, root = spec.partition(":")
    if categories is not None and kind in ("humans", "faust"):
        raise DataSpecError(f"--data {kind} has no categories (bodies only); got categories {list(categories)}")
    found = _open(kind, root, spec, categories, split, cfg, augment, with_normals, with_images)
    if categories is not None and len(found) == 0:
        raise DataSpecError(f"--data {spec}: no shape of the categories {list(categories)} in its {split} split")
    return found


def _open(kind, root, spec, categories, split, cfg, augment, with_normals, with_images):
    common = dict(split=split, n_points=cfg.n_input_points, seed=cfg.seed, **(cfg.augmentation if augment else {}))
    if augment:
        common.update(
            with_normals=cfg.predict_normals if with_normals is None else with_normals,
            with_images=cfg.encoder == "resnet18" if with_images is None else with_images,
        )
    if kind == "objects":
        objects.preprocess_objects()  # builds the cache once, then reuses it
        return dataset.ShapeNetDataset(categories=categories, **common)
    if kind == "humans":
        return humans.HumansDataset(**common)
    if kind not in ("shapenet", "faust", "folder"):
        raise DataSpecError(f"--data: unknown source {kind!r} ({', '.join(SOURCES)})")
    if not root:
        raise DataSpecError(f"--data {kind}: give the folder as {kind}:DIR")
    if not Path(root).is_dir():
        raise DataSpecError(f"--data {spec}: {root} is not a folder")
    if kind == "shapenet":
        return dataset.ShapeNetDataset(root=root, categories=categories, **common)
    if kind == "faust":
        return dataset.FaustDataset(root, **common)
    return dataset.MeshFolderDataset(root, categories=categories, **common)
