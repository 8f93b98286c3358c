"""Contact sheets for checking the canonical pose of the object set (pictures by :mod:`atlasnet_lib.viz`).

``python -m atlasnet_lib.data.plots --out out/contact_sheets`` writes one PNG per category: for every shape, a
fresh render from the canonical front-left view (az 30°, el 25°: the front, -Z, faces the viewer), its cached
render 00 and its cached point cloud seen from the same side. A reader checks the orientation table on them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..files import atomic_write
from ..viz import image_grid, render_mesh, render_points
from . import formats
from .dataset import ShapeNetDataset
from .meshes import load_mesh
from .objects import list_objects, preprocess_objects


def contact_sheet(category, cache=None, root=None, ncols=3):
    """The contact sheet of one category, for checking canonical pose: per shape (train, then test), a fresh
    render from the default view, the cached render 00 and the cached cloud coloured by its normals.

    Args:
        category: the category's name.
        cache: the object cache (default: ``$ATLASNET_CACHE``).
        root: unused (the cache's index names each shape's source file).
        ncols: shapes per row (three pictures each).

    Returns:
        The matplotlib figure.
    """
    cells, titles = [], []
    for split in ("train", "test"):
        ds = ShapeNetDataset(cache, split=split, categories=[category], n_points=2000, normalization="BoundingBox")
        for i, r in enumerate(ds.records):
            V, F = ds.raw_mesh(i)
            item = ds[i]
            cells += [
                render_mesh(V, F, load_mesh(r.mesh).colors, size=180),
                formats.read_render(r.image_dir, 0) if r.image_dir else np.ones((8, 8, 3)),
                render_points(item["points"].numpy(), item["normals"].numpy() * 0.5 + 0.5, size=180),
            ]
            titles += [f"{r.name[:26]} ({split})", "cached render 00", "cached scan, front-left"]
    return image_grid(cells, titles, ncols=ncols * 3, cell=1.8)


def main(argv=None):
    """``python -m atlasnet_lib.data.plots``: build the cache if needed, then one PNG per category in ``--out``."""
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/contact_sheets")
    ap.add_argument("--cache", default=None)
    args = ap.parse_args(argv)
    preprocess_objects(cache=args.cache)
    for category in sorted({e.category for e in list_objects()}):
        fig = contact_sheet(category, args.cache)
        path = Path(args.out) / f"{category}.png"
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=70))
        print(path)


if __name__ == "__main__":
    main()
