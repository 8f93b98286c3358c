"""One dataset interface for every source: the CC0 objects and real ShapeNet (AtlasNet layout), FAUST, a folder
of meshes, and anny humans (``humans.HumansDataset``).

Each item is a dict:

    points    float32 [n_points, 3]   normalised, sampled with a generator seeded by (seed, epoch, index)
    normals   float32 [n_points, 3]   unit normals of those points; the key is ABSENT when the source has none
                                     (an AtlasNet .npy with 3 columns), so default_collate never meets None
    image     float32 [3, 137, 137]  RGB in [0, 1] composited on white; only when renders exist. Train split: a
                                     random view among 1..23, test split: view 0 (the official choice)
    category  str,  name  str
    vertices, faces                  ground-truth mesh in correspondence (humans, FAUST registrations only),
                                     normalised like the points

Sampling: the official code draws ``n_points`` of the 30k cached points with replacement; we draw without
replacement when there are enough. Mesh sources (FAUST, folders, humans) are sampled on the surface
(area-uniform, face normals). ``set_epoch(e)`` changes the draw; the same (seed, epoch, index) always gives
the same item, with or without DataLoader workers. Single view's warped and mixed variants, each with its own
render, wrap a training set (``warped_renders.VariantRenders``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from . import formats, objects
from .meshes import load_mesh
from .paths import cache_root, data_root
from .sampling import normalization_cloud, sample_surface
from .transforms import NORMALIZATIONS, augment, join_at_cut, mixing_cut, normalization_params

DEFAULT_N_POINTS = 2500


@dataclass
class Record:
    """One shape of a dataset: its name and category, and the files its items are made from (any may be None)."""

    name: str
    category: str
    cloud: str | None = None  # AtlasNet .points.ply.npy
    mesh: str | None = None  # mesh file: sampled when there is no cloud, and the ground truth
    image_dir: str | None = None  # folder with 00.png..23.png
    yaw_degrees: float = 0.0  # pose that takes `mesh` into the frame of `cloud` (CC0 objects)
    scale: float = 1.0


class ShapeDataset(torch.utils.data.Dataset):
    """Base class: a list of :class:`Record` s plus the shared sampling / normalisation / augmentation logic.

    Items are dicts as the module docstring lists; item ``i`` of epoch ``e`` is drawn by a generator seeded by
    ``(seed, e, i)``, so it is the same in every process.

    Args:
        records: the shapes, in item order.
        split: ``"train"`` (each item shows a random render, views 1..23) or ``"test"`` (view 0).
        n_points: points per item.
        normalization: ``"UnitBall"``, ``"BoundingBox"`` or ``"Identity"`` (``transforms.NORMALIZATIONS``).
        seed: with the epoch and the index, seeds every draw of an item.
        anisotropic_scaling, axis_rotation, random_flips, random_warp: the augmentations of
            :func:`~atlasnet_lib.data.transforms.augment` (``random_warp``: RMS amplitude, 0 = off), applied alike
            to the points and to ground-truth vertices in correspondence.
        shape_mixing: probability in [0, 1] that an item is joined to another shape of its category at a random
            cut; refused for sources with correspondences (it would break them).
        with_normals, with_images: False leaves the normals / the render out of the items.
    """

    has_correspondences = False

    def __init__(
        self,
        records,
        split="train",
        n_points=DEFAULT_N_POINTS,
        normalization="UnitBall",
        seed=0,
        *,
        anisotropic_scaling=False,
        axis_rotation=False,
        random_flips=False,
        random_warp=0.0,
        shape_mixing=0.0,
        with_normals=True,
        with_images=True,
    ):
        # with_normals / with_images False: items leave out their normals / render. A training set whose network
        # reads neither skips their cost (the warp's per-point Jacobian solve, a PNG decode); every random draw
        # stays the same, so the points are identical either way.
        if normalization not in NORMALIZATIONS:
            raise ValueError(f"normalization must be one of {NORMALIZATIONS}, got {normalization!r}")
        if split not in ("train", "test"):
            raise ValueError(f"split must be 'train' or 'test', got {split!r}")
        self._check_shape_mixing(shape_mixing)
        self.records, self.split, self.n_points = list(records), split, n_points
        self.normalization, self.seed, self.epoch = normalization, seed, 0
        self.augmentation = dict(
            anisotropic_scaling=anisotropic_scaling,
            axis_rotation=axis_rotation,
            random_flips=random_flips,
            random_warp=float(random_warp),
        )
        self.shape_mixing = float(shape_mixing)
        self._by_category: dict[str, list[int]] = {}  # for partners(): built once, not per item
        for j, q in enumerate(self.records):
            self._by_category.setdefault(q.category, []).append(j)
        self._clouds, self._meshes, self._params = {}, {}, {}
        self.with_normals, self.with_images = bool(with_normals), bool(with_images)

    def __len__(self):
        return len(self.records)

    def set_epoch(self, epoch: int):
        """Draw epoch ``epoch``'s items from now on: item ``i``'s points, augmentation, view and mixing are seeded
        by ``(seed, epoch, i)``."""
        self.epoch = int(epoch)

    def _check_shape_mixing(self, probability: float) -> None:
        if not 0 <= probability <= 1:
            raise ValueError(f"shape_mixing is a probability in [0, 1], got {probability}")
        if probability and self.has_correspondences:
            raise ValueError(
                f"{type(self).__name__}: shape_mixing would break the vertex correspondences of its "
                "items (mix only sources without them)"
            )

    def set_shape_mixing(self, probability: float):
        """Change ``shape_mixing`` between epochs (the config's ``mixing_until`` switches it off for the last ones)."""
        self._check_shape_mixing(probability)
        self.shape_mixing = float(probability)

    @property
    def categories(self):
        """The categories of the records, sorted."""
        return sorted({r.category for r in self.records})

    def partners(self, index) -> list[int]:
        """The other items of item ``index``'s category, in record order: what shape mixing joins it to."""
        return [j for j in self._by_category[self.records[index].category] if j != index]

    # --- raw data, overridable -------------------------------------------------------------------------------
    def raw_mesh(self, index):
        """Item ``index``'s ground-truth mesh (V float64 [n, 3], F int64 [m, 3]) in the frame of its point cloud,
        before normalisation; cached. ``FileNotFoundError`` when the item has no mesh."""
        if index not in self._meshes:
            r = self.records[index]
            if r.mesh is None:
                raise FileNotFoundError(f"{r.name}: no ground-truth mesh for this item (pass mesh_root=...)")
            m = load_mesh(r.mesh)
            self._meshes[index] = ((m.V @ objects.yaw_matrix(r.yaw_degrees).T) * r.scale, m.F)
        return self._meshes[index]

    def raw_cloud(self, index):
        """Item ``index``'s full cached cloud (points float32 [N, 3], normals float32 [N, 3] or None) for cloud
        sources, else None (mesh sources); cached."""
        r = self.records[index]
        if r.cloud is None:
            return None
        if index not in self._clouds:
            self._clouds[index] = formats.read_points(r.cloud)
        return self._clouds[index]

    # --- normalisation ---------------------------------------------------------------------------------------
    def normalization_of(self, index):
        """(center float64 [3], scale float) of item ``index``: its normalised points are (x - center) / scale.

        From the item's full cloud (mesh sources: the fixed 30k-point surface sample of
        :func:`~atlasnet_lib.data.sampling.normalization_cloud`), never from an item's subsample, so a shape is
        normalised the same way in every item and its ground-truth mesh exactly like its points; cached."""
        if index not in self._params:
            cloud = self.raw_cloud(index)
            if cloud is None:
                cloud = (normalization_cloud(*self.raw_mesh(index)),)
            self._params[index] = normalization_params(cloud[0], self.normalization)
        return self._params[index]

    def ground_truth_mesh(self, index):
        """Item ``index``'s normalised ground-truth mesh (V float64 [n, 3], F int64 [m, 3]), in the frame of its
        points."""
        V, F = self.raw_mesh(index)
        center, scale = self.normalization_of(index)
        return (V - center) / scale, np.asarray(F, np.int64)

    def held_out_points(self, index, n_points: int | None = None) -> np.ndarray:
        """Points of item ``index``'s shape that its item's ``points`` do not contain, for measuring a fit.

        A network fitted to the item's points (test-time refinement) is measured against these, never against the
        points it was fitted to. Cloud sources: a sample of the cloud's other points; mesh sources: an independent
        surface sample. Fixed per (seed, epoch, index).

        Args:
            index: the item.
            n_points: how many (default: as many as an item has).

        Returns:
            float32 [n_points, 3] in the item's normalised, un-augmented frame. ``ValueError`` when the cloud has
            fewer other points than that.
        """
        n = self.n_points if n_points is None else int(n_points)
        cloud = self.raw_cloud(index)
        # a different stream from __getitem__'s ([seed, epoch, index]), fixed per item
        rng = np.random.default_rng([self.seed, self.epoch, index, 1])
        if cloud is not None:
            P = cloud[0]
            used = np.random.default_rng([self.seed, self.epoch, index]).choice(
                len(P), self.n_points, replace=len(P) < self.n_points
            )
            rest = np.setdiff1d(np.arange(len(P)), used)
            if len(rest) < n:
                raise ValueError(
                    f"{self.records[index].name}: its cloud has {len(rest)} points besides the item's "
                    f"{self.n_points}, fewer than the {n} held-out points asked for"
                )
            points = P[rng.choice(rest, n, replace=False)]
        else:
            points, _ = sample_surface(*self.raw_mesh(index), n, rng)
        center, scale = self.normalization_of(index)
        return ((points - center) / scale).astype(np.float32)

    # --- items -----------------------------------------------------------------------------------------------
    def draw_points(self, index, rng):
        """An item's points before any augmentation: (points float32 [n_points, 3] normalised, normals
        [n_points, 3] or None) of item ``index``, drawn with the generator ``rng``. Normals are None when the source
        has none or ``with_normals`` is False."""
        cloud = self.raw_cloud(index)
        if cloud is not None:
            P, N = cloud
            pick = rng.choice(len(P), self.n_points, replace=len(P) < self.n_points)
            points, normals = P[pick], (None if N is None else N[pick])
        else:
            V, F = self.raw_mesh(index)
            points, normals = sample_surface(V, F, self.n_points, rng)
        center, scale = self.normalization_of(index)
        return ((points - center) / scale).astype(np.float32), normals if self.with_normals else None

    def __getitem__(self, index):
        """Item ``index`` of the current epoch (see :meth:`item`)."""
        return self.item(index)

    def item(self, index, render: bool = True) -> dict:
        """Item ``index`` of the current epoch: a dict as the module docstring lists (points, normals, image,
        category, name, vertices, faces).

        ``render=False`` leaves its render out, for a wrapper that brings its own
        (``warped_renders.VariantRenders``); its points are the same either way."""
        r = self.records[index]
        rng = np.random.default_rng([self.seed, self.epoch, index])
        points, normals = self.draw_points(index, rng)
        item = {"category": r.category, "name": r.name}
        extra = self.correspondence_vertices(index)
        if any(self.augmentation.values()):
            # One augmentation for points and ground-truth vertices alike, so correspondences survive it.
            state = rng.bit_generator.state
            points, normals = augment(points, normals, rng, **self.augmentation)
            if extra is not None:
                rng.bit_generator.state = state
                extra, _ = augment(extra, None, rng, **self.augmentation)
        if self.shape_mixing:
            # its own stream, so the unmixed items draw what they drew without mixing
            mix_rng = np.random.default_rng([self.seed, self.epoch, index, 2])
            points, normals = self._mix(index, points, normals, mix_rng)
        item["points"] = torch.from_numpy(np.ascontiguousarray(points))
        if normals is not None:
            item["normals"] = torch.from_numpy(np.ascontiguousarray(normals, dtype=np.float32))
        if r.image_dir is not None and self.with_images and render:
            view = int(rng.integers(1, 24)) if self.split == "train" else 0
            item["image"] = torch.from_numpy(formats.composite_on_white(formats.read_render(r.image_dir, view)))
        if extra is not None:
            item["vertices"] = torch.from_numpy(np.ascontiguousarray(extra, dtype=np.float32))
            item["faces"] = torch.from_numpy(np.asarray(self.raw_mesh(index)[1], np.int64))
        return item

    def _mix(self, index, points, normals, rng):
        """With probability ``shape_mixing``: this item's points on one side of a random axis-aligned cut, another
        same-category item's on the other (a new shape made of two real shapes' parts -- a chair's back and seat
        over another chair's legs), resampled to ``n_points``. The partner is augmented independently."""
        if rng.random() >= self.shape_mixing:
            return points, normals
        same = self.partners(index)
        if not same:
            return points, normals
        j = int(rng.choice(same))
        other, other_normals = self.draw_points(j, rng)
        if any(self.augmentation.values()):
            other, other_normals = augment(other, other_normals, rng, **self.augmentation)
        if (normals is None) != (other_normals is None):
            return points, normals
        axis, cut = mixing_cut(points, other, rng)
        joined = join_at_cut((points, normals), (other, other_normals), axis, cut)
        if joined is None:
            return points, normals
        P, N = joined
        pick = rng.choice(len(P), self.n_points, replace=len(P) < self.n_points)
        return P[pick].astype(np.float32), None if N is None else N[pick].astype(np.float32)

    def correspondence_vertices(self, index):
        """Item ``index``'s normalised vertices (float32 [n, 3]) for sources whose meshes share one topology
        (vertex i ↔ vertex i), else None."""
        if not self.has_correspondences:
            return None
        return self.ground_truth_mesh(index)[0].astype(np.float32)


class ShapeNetDataset(ShapeDataset):
    """AtlasNet's layout under ``root`` (default: the CC0 object cache, ``$ATLASNET_CACHE``, built on first use).

    The split is ``root/split.json`` when it exists (written for the CC0 set), else the official rule (first 80% of
    sorted ids per category). Items carry the cloud's points and normals and, where renders exist, an image.

    Args:
        root: the folder with ``ShapeNetV1PointCloud`` (and ``ShapeNetV1Renderings``); real ShapeNet: AtlasNet's
            ``dataset/data`` folder.
        split: ``"train"`` or ``"test"``.
        categories: category names (``formats.CATEGORY_SYNSETS``) or synset ids to keep (default: all).
        n_points, normalization, seed: as :class:`ShapeDataset`.
        mesh_root: real ShapeNet's ShapeNetCore.v1 folder, for ground-truth meshes
            (``<mesh_root>/<synset>/<id>/model.obj``); the CC0 cache finds its meshes by its own index.
        **augmentation: :class:`ShapeDataset`'s keyword arguments (augmentations, ``with_normals``, ...).
    """

    def __init__(
        self,
        root=None,
        split="train",
        categories=None,
        n_points=DEFAULT_N_POINTS,
        normalization="UnitBall",
        seed=0,
        mesh_root=None,
        **augmentation,
    ):
        if root is None and not (cache_root() / objects.INDEX_FILE).is_file():
            objects.preprocess_objects()  # the CC0 cache, built on first use (as HumansDataset builds its bodies)
        root = cache_root(root)
        shapes = formats.list_atlasnet(root, categories)
        split_table = formats.read_split(root)
        if split_table is not None:
            keep = set(split_table[split])
            shapes = [s for s in shapes if f"{s[1]}/{s[2]}" in keep]
        else:
            by_synset = {}
            for s in shapes:
                by_synset.setdefault(s[1], []).append(s)
            shapes = []
            for items in by_synset.values():
                cut = int(len(items) * 0.8)
                shapes += items[:cut] if split == "train" else items[cut:]
        index = objects.read_index(root)
        records = []
        for category, synset, shape_id in shapes:
            image_dir = formats.rendering_dir(root, synset, shape_id)
            row = index.get(f"{synset}/{shape_id}")
            mesh, yaw, scale = None, 0.0, 1.0
            if row is not None:
                mesh, yaw, scale = row["source"], float(row["yaw_degrees"]), float(row["scale"])
                if not Path(mesh).is_file():  # the object set moved: look in the current data root
                    mesh = str(data_root() / row["file"])
            elif mesh_root is not None:
                mesh = str(Path(mesh_root) / synset / shape_id / "model.obj")
            records.append(
                Record(
                    shape_id,
                    category,
                    cloud=str(formats.points_path(root, synset, shape_id)),
                    mesh=mesh,
                    image_dir=str(image_dir) if formats.count_renders(image_dir) else None,
                    yaw_degrees=yaw,
                    scale=scale,
                )
            )
        super().__init__(records, split, n_points, normalization, seed, **augmentation)


class FaustDataset(ShapeDataset):
    """FAUST's training meshes, sampled on their surface.

    Split: tr_*_000..079 train, 080..099 test, i.e. subjects 0-7 vs 8-9 (FAUST orders files subject-major,
    10 poses each), so test bodies are unseen people.

    Args:
        root: the FAUST folder (with ``training/registrations`` or ``training/scans``).
        split: ``"train"`` or ``"test"``.
        subset: ``"registrations"`` (meshes in correspondence: items carry ``vertices`` / ``faces``) or
            ``"scans"`` (raw scans, no correspondence).
        n_points, normalization, seed, **augmentation: as :class:`ShapeDataset`.
    """

    def __init__(
        self,
        root,
        split="train",
        subset="registrations",
        n_points=DEFAULT_N_POINTS,
        normalization="UnitBall",
        seed=0,
        **augmentation,
    ):
        files = formats.faust_files(root, subset)
        files = [f for f in files if (int(f.stem[-3:]) < 80) == (split == "train")]
        self.has_correspondences = subset == "registrations"
        records = [Record(f.stem, "human", mesh=str(f)) for f in files]
        super().__init__(records, split, n_points, normalization, seed, **augmentation)


class MeshFolderDataset(ShapeDataset):
    """Any folder of meshes trimesh reads, sampled on their surface; the category is the file's parent folder
    relative to ``root`` (``root``'s own name for files directly in it).

    Split per category with the same seeded 80/20 rule as the CC0 set (:func:`~atlasnet_lib.data.objects.split_names`).

    Args:
        root: the folder, searched recursively (:func:`~atlasnet_lib.data.formats.mesh_files`).
        split: ``"train"`` or ``"test"``.
        categories: the categories to keep (default: all).
        n_points, normalization, seed, **augmentation: as :class:`ShapeDataset`.
        split_seed: seed of the train/test split, independent of ``seed``.
    """

    def __init__(
        self,
        root,
        split="train",
        categories=None,
        n_points=DEFAULT_N_POINTS,
        normalization="UnitBall",
        seed=0,
        split_seed=0,
        **augmentation,
    ):
        root = Path(root)
        by_cat = {}
        for f in formats.mesh_files(root):
            rel = f.relative_to(root)
            category = rel.parent.as_posix() if rel.parent != Path(".") else root.name
            if categories is None or category in categories:
                by_cat.setdefault(category, []).append(rel.as_posix())
        records = []
        for category, rels in sorted(by_cat.items()):
            chosen = objects.split_names(rels, seed=split_seed)[0 if split == "train" else 1]
            records += [Record(Path(rel).stem, category, mesh=str(root / rel)) for rel in chosen]
        super().__init__(records, split, n_points, normalization, seed, **augmentation)


class FirstItems(torch.utils.data.Dataset):
    """The first ``n`` items of ``dataset`` (all of them if it has fewer), forwarding ``set_epoch`` and
    ``set_shape_mixing`` -- e.g. a cheap measure of the fit on a large training split."""

    def __init__(self, dataset, n: int):
        self.dataset, self.n = dataset, min(int(n), len(dataset))

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        if not 0 <= i < self.n:
            raise IndexError(f"index {i} out of range for the first {self.n} items")
        return self.dataset[i]

    def set_epoch(self, epoch: int):
        """The wrapped dataset's :meth:`ShapeDataset.set_epoch`."""
        self.dataset.set_epoch(epoch)

    def set_shape_mixing(self, probability: float):
        """The wrapped dataset's :meth:`ShapeDataset.set_shape_mixing`."""
        self.dataset.set_shape_mixing(probability)
