"""Warped renders: extra single-view training pairs made from the training shapes themselves (not official).

Single view learns image -> shape from ~100 training shapes here, and it memorises them: it fits its training
renders far better than the test ones (``docs/recipe.md``). The auto-encoders are helped by a smooth random warp of the
training shapes (``random_warp``); a single-view network cannot use that augmentation as it is, because the render
would no longer show the target.
So each training shape gets ``n_variants`` warped copies, each with its own render:

- variant k of a shape is the smooth warp (:func:`~atlasnet_lib.data.transforms.smooth_warp`, RMS amplitude
  ``warped_amplitude``, default ``AMPLITUDE``, in the normalised frame) drawn from a generator seeded by
  (seed, shape name, k);
- its mesh -- the shape's canonical mesh in the same normalised frame, subdivided -- is warped by that map and
  rendered once, from a random 3D-R2N2 view, with the renders' camera and shading; the renders are cached
  (``<cache>/warped_renders/v1_a<amplitude>_seed<seed>/<synset>/<id>/00.png..``) and built once;
- at training time the item's sampled points are warped by the same map (the same generator draws the same
  waves), so the points and the picture show one shape.

``mixed_renders`` does the same with shape mixing (the auto-encoders' ``shape_mixing``): mixed variant k of a shape
is cut by an axis-aligned plane and joined to the other side of another training shape of its category, both picked
by a generator seeded by (seed, shape name, k). The joined mesh is rendered once (cached under
``<cache>/mixed_renders/v1_seed<seed>/``, with the cut and the joined shape's normalisation in ``mix.json``); at
training time the item's points below the cut and the partner's above it, resampled and normalised as one shape,
are the target. A shape with no other shape in its category has no mixed variants (its items use the others).

:class:`VariantRenders` wraps a training set (a ShapeDataset with renders and every item's ground-truth mesh: the CC0
objects have them; real ShapeNet: ``mesh_root``), builds the missing variants once, and makes ``variant_share`` of its
items a variant -- what ``open_dataset`` does for a config with ``warped_renders`` / ``mixed_renders``:

    train = VariantRenders(ShapeNetDataset(split="train", with_normals=False), warped_renders=16, mixed_renders=16)

With real ShapeNet the variants are drawn by this project's ray-caster while the other renders are 3D-R2N2's Blender
images, so the two kinds of training picture differ in style.
"""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ..checks import InputError
from ..files import atomic_write
from ..viz import raycast
from ..viz.rays import as_trimesh
from . import formats
from .objects import canonical_mesh
from .paths import cache_root
from .sampling import normalization_cloud
from .transforms import join_at_cut, mixing_cut, normalization_params, smooth_warp

AMPLITUDE = 0.05  # default RMS amplitude of the warps: the auto-encoders' random_warp
MAX_EDGE = 0.1  # meshes are subdivided to edges this long (normalised frame) before they are warped
SHARE = 0.5  # default fraction of the training items drawn from the variants (warped or mixed)
VERSION = 1  # bump when the rendering of a variant changes, so old caches are not reused


def variant_generator(seed: int, name: str, k: int) -> np.random.Generator:
    """The generator of variant ``k`` of shape ``name``: its warp first, then its view."""
    return np.random.default_rng([int(seed), zlib.crc32(name.encode()), int(k), 4])


def warp_variant(points, normals, seed: int, name: str, k: int, amplitude: float = AMPLITUDE):
    """Points (and normals) of shape ``name`` moved by its warped variant ``k``'s warp.

    Args:
        points: [n, 3] in the shape's normalised frame.
        normals: unit normals [n, 3], or None.
        seed: the dataset's seed.
        name: the shape's name (its record's).
        k: the variant.
        amplitude: RMS amplitude of the warp.

    Returns:
        (points float64 [n, 3], normals float64 [n, 3] or None), as
        :func:`~atlasnet_lib.data.transforms.smooth_warp`: the same map as the variant's render.
    """
    return smooth_warp(points, normals, variant_generator(seed, name, k), amplitude)


def variants_dir(cache, seed: int, image_dir, amplitude: float = AMPLITUDE) -> Path:
    """Where the variants of the shape whose renders are in ``image_dir`` (``.../<synset>/<id>/rendering``) go."""
    synset, shape_id = Path(image_dir).parts[-3:-1]
    return Path(cache) / "warped_renders" / f"v{VERSION}_a{amplitude:g}_seed{seed}" / synset / shape_id


def subdivided_mesh(dataset, i: int):
    """Item ``i``'s canonical mesh in its normalised frame (the frame of its cloud and of the renders), subdivided to
    edges of ``MAX_EDGE``: (V float64 [n, 3], F [m, 3], face colours float32 [m, 3] RGB in [0, 1]).

    Subdivided because a warp moves vertices (a low-poly model's long edges would stay straight where the warped
    points bend; edges of 0.1 follow the waves, 1.3 units long at least, to ~1e-3) and a cut keeps whole faces
    (small ones keep it close to the plane)."""
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    r = dataset.records[i]
    mesh = canonical_mesh(r.mesh, r.yaw_degrees, r.scale)
    center, scale = dataset.normalization_of(i)
    V, F, parent = trimesh.remesh.subdivide_to_size(
        (mesh.V - center) / scale, mesh.F, MAX_EDGE, max_iter=12, return_index=True
    )
    return V, F, raycast.vertex_to_face_colors(mesh.F, mesh.colors)[parent]


def build_warped_renders(dataset, n_variants: int, cache, amplitude: float = AMPLITUDE, progress: bool = True) -> int:
    """Render the warped variants of every item of ``dataset`` that does not have them yet, into ``cache``.

    Args:
        dataset: a ShapeDataset with renders and ground-truth meshes.
        n_variants: variants per shape.
        cache: the cache folder (see :func:`variants_dir`).
        amplitude: RMS amplitude of the warps.
        progress: show a progress bar.

    Returns:
        int: how many shapes were rendered.
    """
    todo = [
        i
        for i, r in enumerate(dataset.records)
        if formats.count_renders(variants_dir(cache, dataset.seed, r.image_dir, amplitude)) < n_variants
    ]
    for i in tqdm(todo, desc="warped renders", disable=not progress or not todo):
        r = dataset.records[i]
        V, F, face_colors = subdivided_mesh(dataset, i)
        images, views = [], []
        for k in range(n_variants):
            rng = variant_generator(dataset.seed, r.name, k)
            warped, _ = smooth_warp(V, None, rng, amplitude)
            ((az, el),) = raycast.random_views(1, rng.integers(2**32))
            images.append(raycast.render_view(as_trimesh(raycast.unit_ball(warped), F), face_colors, az, el))
            views.append((az, el))
        formats.write_renders(
            variants_dir(cache, dataset.seed, r.image_dir, amplitude),
            images,
            np.array(views),
            raycast.metadata_lines(views),
        )
    return len(todo)


def mixed_dir(cache, seed: int, image_dir) -> Path:
    """Where the mixed variants of the shape whose renders are in ``image_dir`` go."""
    synset, shape_id = Path(image_dir).parts[-3:-1]
    return Path(cache) / "mixed_renders" / f"v{VERSION}_seed{seed}" / synset / shape_id


def _normalised_cloud(dataset, i: int) -> np.ndarray:
    """Item ``i``'s full cloud (mesh sources: the fixed normalisation sample) in its normalised frame."""
    cloud = dataset.raw_cloud(i)
    P = cloud[0] if cloud is not None else normalization_cloud(*dataset.raw_mesh(i))
    center, scale = dataset.normalization_of(i)
    return (np.asarray(P, np.float64) - center) / scale


def mix_plan(dataset, i: int, k: int) -> dict | None:
    """The plan of mixed variant ``k`` of item ``i``, drawn from a generator seeded by (seed, name, k); None if
    ``i`` has no partner.

    Returns:
        dict (JSON-ready): ``partner`` (the other shape's name), ``axis`` and ``cut`` (the cut in the normalised
        frames), ``center`` and ``scale`` (the joined shape's normalisation, by the dataset's mode) and
        ``view_seed`` (the render's view).
    """
    # in name order, so the pick (cached in mix.json) does not depend on the order of the files
    partners = sorted(dataset.partners(i), key=lambda j: dataset.records[j].name)
    if not partners:
        return None
    r = dataset.records[i]
    rng = np.random.default_rng([int(dataset.seed), zlib.crc32(r.name.encode()), int(k), 5])
    j = partners[int(rng.integers(len(partners)))]
    A, B = _normalised_cloud(dataset, i), _normalised_cloud(dataset, j)
    axis, cut = mixing_cut(A, B, rng)
    cut = float(cut)
    joined, _ = join_at_cut((A, None), (B, None), axis, cut, both_sides=False)
    center, scale = normalization_params(joined, dataset.normalization)
    return {
        "partner": dataset.records[j].name,
        "axis": axis,
        "cut": cut,
        "center": [float(c) for c in center],
        "scale": float(scale),
        "view_seed": int(rng.integers(2**32)),
    }


def mix_points(a, b, plan: dict, n: int, rng):
    """The target of a mixed variant: the item's points below the cut, its partner's above, renormalised as one shape.

    Args:
        a: (points [n_a, 3], normals or None) of the item, normalised.
        b: the same of its partner.
        plan: the variant's :func:`mix_plan`.
        n: how many points.
        rng: the ``np.random.Generator`` that draws them.

    Returns:
        (points float32 [n, 3], normals float32 [n, 3] or None) in the joined shape's normalised frame.
        ``ValueError`` when neither side of the cut has a point.
    """
    joined = join_at_cut(a, b, plan["axis"], plan["cut"], both_sides=False)
    if joined is None:
        raise ValueError(f"mixed variant with partner {plan['partner']}: no point on either side of its cut")
    P, N = joined
    pick = rng.choice(len(P), n, replace=len(P) < n)
    P = ((P[pick] - np.asarray(plan["center"])) / plan["scale"]).astype(np.float32)
    return P, None if N is None else N[pick].astype(np.float32)


def read_mix_plans(cache, seed: int, image_dir) -> list[dict]:
    """The :func:`mix_plan` s stored with a shape's mixed variants (``mix.json``), in variant order."""
    return json.loads((mixed_dir(cache, seed, image_dir) / "mix.json").read_text())


def build_mixed_renders(dataset, n_variants: int, cache, progress: bool = True) -> int:
    """Render the ``n_variants`` mixed variants of every item of ``dataset`` that has a partner and does not have
    them yet, into ``cache`` (their plans in ``mix.json`` beside the renders); returns how many shapes were
    rendered."""

    def done(i):
        d = mixed_dir(cache, dataset.seed, dataset.records[i].image_dir)
        return (
            (d / "mix.json").is_file()
            and formats.count_renders(d) >= n_variants
            and len(read_mix_plans(cache, dataset.seed, dataset.records[i].image_dir)) >= n_variants
        )

    todo = [i for i in range(len(dataset.records)) if dataset.partners(i) and not done(i)]
    meshes = {}

    def normalised_mesh(i):  # each shape is the partner of several others: subdivided once
        if i not in meshes:
            meshes[i] = subdivided_mesh(dataset, i)
        return meshes[i]

    by_name = {r.name: j for j, r in enumerate(dataset.records)}
    for i in tqdm(todo, desc="mixed renders", disable=not progress or not todo):
        r = dataset.records[i]
        plans, images, views = [], [], []
        for k in range(n_variants):
            plan = mix_plan(dataset, i, k)
            axis, cut = plan["axis"], plan["cut"]
            parts = []
            for j, below in ((i, True), (by_name[plan["partner"]], False)):
                V, F, colors = normalised_mesh(j)
                side = V[F].mean(1)[:, axis] < cut  # whole faces, by their centroid's side of the cut
                keep = side if below else ~side
                parts.append((V, F[keep], colors[keep]))
            offset = len(parts[0][0])
            V = np.concatenate([parts[0][0], parts[1][0]])
            F = np.concatenate([parts[0][1], parts[1][1] + offset])
            colors = np.concatenate([parts[0][2], parts[1][2]])
            used, F = np.unique(F, return_inverse=True)  # only the kept faces' vertices: they frame the render
            V, F = V[used], F.reshape(-1, 3)
            ((az, el),) = raycast.random_views(1, plan["view_seed"])
            images.append(raycast.render_view(as_trimesh(raycast.unit_ball(V), F), colors, az, el))
            views.append((az, el))
            plans.append(plan)
        folder = mixed_dir(cache, dataset.seed, r.image_dir)
        formats.write_renders(folder, images, np.array(views), raycast.metadata_lines(views))
        atomic_write(folder / "mix.json", lambda tmp: Path(tmp).write_text(json.dumps(plans, indent=1) + "\n"))
    return len(todo)


def check_renderable(dataset) -> None:
    """One clear error when warped renders cannot be made for ``dataset``'s items."""
    missing = [r.name for r in dataset.records if r.image_dir is None or r.mesh is None]
    if missing:
        raise InputError(
            f"warped_renders / mixed_renders need every training item's renders and ground-truth mesh; "
            f"{len(missing)} of {len(dataset.records)} lack one (e.g. {missing[0]}; real ShapeNet: "
            "pass mesh_root=ShapeNetCore.v1)"
        )


class VariantRenders(torch.utils.data.Dataset):
    """A single-view training set of ``dataset``'s items in which ``variant_share`` of them (drawn per item and
    epoch) are one of their shape's warped or mixed variants: its points and its own render. The variants missing
    from ``cache`` are rendered here, once.

    Args:
        dataset: a ShapeDataset with renders (``with_images=True``), every item's ground-truth mesh, and no shape
            augmentation of its own (it would change the shape and not the render).
        warped_renders: warped variants per shape.
        mixed_renders: mixed variants per shape (a shape alone in its category has none).
        warped_amplitude: RMS amplitude of the warps, > 0.
        variant_share: the fraction of items that are a variant, in [0, 1].
        cache: the cache folder (default: ``$ATLASNET_CACHE``).
        progress: show progress bars while rendering.
    """

    def __init__(
        self,
        dataset,
        warped_renders: int = 0,
        mixed_renders: int = 0,
        warped_amplitude: float = AMPLITUDE,
        variant_share: float = SHARE,
        cache=None,
        progress: bool = True,
    ):
        if not 0 <= variant_share <= 1:
            raise ValueError(f"variant_share is a fraction in [0, 1], got {variant_share}")
        if not dataset.with_images:
            raise ValueError("warped_renders / mixed_renders are renders of new shapes: they need with_images=True")
        for name, n in (("warped_renders", warped_renders), ("mixed_renders", mixed_renders)):
            if n < 0:
                raise ValueError(f"{name} is a number of variants per shape, >= 0; got {n}")
        if not warped_renders + mixed_renders:
            raise ValueError("VariantRenders: no variants asked for (warped_renders and mixed_renders are both 0)")
        on = [k for k, v in {**dataset.augmentation, "shape_mixing": dataset.shape_mixing}.items() if v]
        if on:
            raise ValueError(
                f"warped_renders / mixed_renders pair each new shape with its own render; other shape "
                f"augmentations ({', '.join(on)}) would change the shape and not the render: switch them "
                "off"
            )
        if warped_amplitude <= 0:
            raise ValueError(f"warped_amplitude is an RMS displacement, > 0; got {warped_amplitude}")
        check_renderable(dataset)
        self.dataset, self.cache = dataset, cache_root(cache)
        self.warped_renders, self.mixed_renders = int(warped_renders), int(mixed_renders)
        self.warped_amplitude, self.variant_share = float(warped_amplitude), float(variant_share)
        if self.warped_renders:
            build_warped_renders(dataset, self.warped_renders, self.cache, self.warped_amplitude, progress)
        self._mix_plans = {}  # item -> its mixed variants' plans, with the partner's index
        if self.mixed_renders:
            build_mixed_renders(dataset, self.mixed_renders, self.cache, progress)
            by_name = {r.name: j for j, r in enumerate(dataset.records)}
            for i, r in enumerate(dataset.records):
                if (mixed_dir(self.cache, dataset.seed, r.image_dir) / "mix.json").is_file():
                    plans = read_mix_plans(self.cache, dataset.seed, r.image_dir)[: self.mixed_renders]
                    self._mix_plans[i] = [dict(p, partner_index=by_name[p["partner"]]) for p in plans]

    def __len__(self):
        return len(self.dataset)

    def set_epoch(self, epoch: int):
        """The wrapped dataset's :meth:`~atlasnet_lib.data.dataset.ShapeDataset.set_epoch`; it also changes which
        items are variants."""
        self.dataset.set_epoch(epoch)

    def __getitem__(self, index):
        """Item ``index``: the dataset's item, or with probability ``variant_share`` a variant's points and
        render."""
        ds, r = self.dataset, self.dataset.records[index]
        # its own stream, fixed per (seed, epoch, item); the variant's warp or cut is fixed per (seed, shape,
        # variant), as its render
        rng = np.random.default_rng([ds.seed, ds.epoch, index, 3])
        variant = None
        if rng.random() < self.variant_share:
            variant = int(rng.integers(self.warped_renders + self.mixed_renders))
            if variant >= self.warped_renders and index not in self._mix_plans:
                variant = None  # no partner, no mixed variant: the real render
        if variant is None:
            return ds[index]
        item = ds.item(index, render=False)
        points, normals = item["points"].numpy(), item["normals"].numpy() if "normals" in item else None
        if variant < self.warped_renders:
            points, normals = warp_variant(points, normals, ds.seed, r.name, variant, self.warped_amplitude)
            points = points.astype(np.float32)
            folder = variants_dir(self.cache, ds.seed, r.image_dir, self.warped_amplitude)
        else:
            variant -= self.warped_renders
            plan = self._mix_plans[index][variant]
            partner = ds.draw_points(plan["partner_index"], rng)
            points, normals = mix_points((points, normals), partner, plan, ds.n_points, rng)
            folder = mixed_dir(self.cache, ds.seed, r.image_dir)
        item["points"] = torch.from_numpy(np.ascontiguousarray(points))
        if normals is not None:
            item["normals"] = torch.from_numpy(np.ascontiguousarray(normals, dtype=np.float32))
        item["image"] = torch.from_numpy(formats.composite_on_white(formats.read_render(folder, variant)))
        return item
