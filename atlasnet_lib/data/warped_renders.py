"""Warped renders: extra single-view training pairs made from the training shapes themselves (not official).

Single view learns image -> shape from ~100 training shapes here, and it memorises them (train Chamfer 3.2 x10^3,
test 9.9). The auto-encoders were helped by a smooth random warp of the training shapes (``random_warp``); a
single-view network cannot use that augmentation as it is, because the render would no longer show the target.
So each training shape gets ``n_variants`` warped copies, each with its own render:

- variant k of a shape is the smooth warp (:func:`~atlasnet_lib.data.transforms.smooth_warp`, RMS amplitude
  ``warped_amplitude``, default ``AMPLITUDE``, in the normalised frame) drawn from a generator seeded by (seed, shape name, k);
- its mesh -- the shape's canonical mesh in the same normalised frame, subdivided -- is warped by that map and
  rendered once, from a random 3D-R2N2 view, with the renders' camera and shading; the renders are cached
  (``<cache>/warped_renders/v1_a<amplitude>_seed<seed>/<synset>/<id>/00.png..``) and built once;
- at training time the item's sampled points are warped by the same map (the same generator draws the same
  waves), so the points and the picture show one shape.

It needs every training item's ground-truth mesh (the CC0 objects have them; real ShapeNet: ``mesh_root``). With
real ShapeNet the variants are drawn by this project's ray-caster while the other renders are 3D-R2N2's Blender
images, so the two kinds of training picture differ in style.
"""
from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from ..checks import InputError
from . import formats
from .transforms import smooth_warp

AMPLITUDE = 0.05  # default RMS amplitude of the warps: the auto-encoders' random_warp
MAX_EDGE = 0.1  # meshes are subdivided to edges this long (normalised frame) before they are warped
SHARE = 0.5  # fraction of the training items drawn from the warped variants
VERSION = 1  # bump when the rendering of a variant changes, so old caches are not reused


def variant_generator(seed: int, name: str, k: int) -> np.random.Generator:
    """The generator of variant ``k`` of shape ``name``: its warp first, then its view."""
    return np.random.default_rng([int(seed), zlib.crc32(name.encode()), int(k), 4])


def warp_variant(points, normals, seed: int, name: str, k: int, amplitude: float = AMPLITUDE):
    """Points (and normals) of shape ``name`` in its normalised frame, moved by variant ``k``'s warp."""
    return smooth_warp(points, normals, variant_generator(seed, name, k), amplitude)


def variants_dir(cache, seed: int, image_dir, amplitude: float = AMPLITUDE) -> Path:
    """Where the variants of the shape whose renders are in ``image_dir`` (``.../<synset>/<id>/rendering``) go."""
    synset, shape_id = Path(image_dir).parts[-3:-1]
    return Path(cache) / "warped_renders" / f"v{VERSION}_a{amplitude:g}_seed{seed}" / synset / shape_id


def build_warped_renders(dataset, n_variants: int, cache, amplitude: float = AMPLITUDE, progress: bool = True) -> int:
    """Render the ``n_variants`` warped variants (RMS ``amplitude``) of every item of ``dataset`` (a ShapeDataset
    with renders and ground-truth meshes) that does not have them yet; returns how many shapes were rendered."""
    from tqdm.auto import tqdm

    import trimesh

    from ..viz import raycast
    from .objects import canonical_mesh
    from .rays import as_trimesh

    todo = [i for i, r in enumerate(dataset.records)
            if formats.count_renders(variants_dir(cache, dataset.seed, r.image_dir, amplitude)) < n_variants]
    for i in tqdm(todo, desc="warped renders", disable=not progress or not todo):
        r = dataset.records[i]
        mesh = canonical_mesh(r.mesh, r.yaw_degrees, r.scale)  # the frame of the cloud (and of the renders)
        center, scale = dataset.normalization_of(i)
        # Subdivided first: a warp moves vertices, and a low-poly model's long edges would stay straight where the
        # warped points bend (edges of 0.1 follow the waves, 1.3 units long at least, to ~1e-3).
        face_colors = raycast.vertex_to_face_colors(mesh.F, mesh.colors)
        V, F, parent = trimesh.remesh.subdivide_to_size((mesh.V - center) / scale, mesh.F, MAX_EDGE, max_iter=12,
                                                        return_index=True)
        images, views = [], []
        for k in range(n_variants):
            rng = variant_generator(dataset.seed, r.name, k)
            warped, _ = smooth_warp(V, None, rng, amplitude)
            (az, el), = raycast.random_views(1, rng.integers(2**32))
            images.append(raycast.render_view(as_trimesh(raycast.unit_ball(warped), F), face_colors[parent], az, el))
            views.append((az, el))
        formats.write_renders(variants_dir(cache, dataset.seed, r.image_dir, amplitude), images, np.array(views),
                              raycast.metadata_lines(views))
    return len(todo)


def check_renderable(dataset) -> None:
    """One clear error when warped renders cannot be made for ``dataset``'s items."""
    missing = [r.name for r in dataset.records if r.image_dir is None or r.mesh is None]
    if missing:
        raise InputError(f"warped_renders needs every training item's renders and ground-truth mesh; "
                         f"{len(missing)} of {len(dataset.records)} lack one (e.g. {missing[0]}; real ShapeNet: "
                         "pass mesh_root=ShapeNetCore.v1)")
