"""Grids of shapes and renders per category (matplotlib), for the notebooks and for checking the data.

``python -m atlasnet_lib.data.plots --out out/contact_sheets`` writes one PNG per category: for every shape, a
fresh render from the canonical front-left view (az 30°, el 25°: the front, -Z, faces the viewer), its cached
render 00 and its cached point cloud seen from the same side. A reader checks the orientation table on them.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def _to_plot(points):
    # Y-up data -> matplotlib's Z-up axes by a proper rotation (x, -z, y): no mirror image.
    p = np.asarray(points)
    return p[:, 0], -p[:, 2], p[:, 1]


def draw_points(ax, points, normals=None, elev=25, azim=60, size=2.0):
    """A 3D scatter of a Y-up cloud on a matplotlib 3D axis; azim 60 looks at the front (-Z) from the left."""
    x, y, z = _to_plot(points)
    color = None if normals is None else (np.asarray(normals) * 0.5 + 0.5).clip(0, 1)
    ax.scatter(x, y, z, s=size, c=color if color is not None else z, linewidths=0)
    r = np.abs(np.asarray(points)).max()
    ax.set_xlim(-r, r), ax.set_ylim(-r, r), ax.set_zlim(-r, r)
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()


def plot_grid(cells, titles=None, ncols=6, cell_size=2.0, row_labels=None):
    """Draw a grid. Each cell is an image array (H,W[,C]) or ("points", points, normals); returns the figure."""
    import matplotlib.pyplot as plt

    n = len(cells)
    nrows = max(1, (n + ncols - 1) // ncols)
    fig = plt.figure(figsize=(cell_size * ncols, cell_size * nrows))
    for k, cell in enumerate(cells):
        if isinstance(cell, tuple) and cell and cell[0] == "points":
            ax = fig.add_subplot(nrows, ncols, k + 1, projection="3d")
            draw_points(ax, cell[1], cell[2] if len(cell) > 2 else None)
        else:
            ax = fig.add_subplot(nrows, ncols, k + 1)
            ax.imshow(cell)
            ax.set_axis_off()
        if titles is not None:
            ax.set_title(titles[k], fontsize=7)
    fig.tight_layout()
    return fig


def plot_dataset(dataset, per_category=6, show=("image", "points"), seed=0):
    """Grid of up to ``per_category`` items per category of any dataset of this package: one row per category,
    each item as its image (when present) and/or its sampled points."""
    rng = np.random.default_rng(seed)
    cells, titles = [], []
    by_cat = {}
    for i, r in enumerate(dataset.records):
        by_cat.setdefault(r.category, []).append(i)
    for cat, ids in sorted(by_cat.items()):
        chosen = sorted(rng.choice(ids, min(per_category, len(ids)), replace=False))
        for i in chosen:
            item = dataset[int(i)]
            if "image" in show and "image" in item:
                cells.append(item["image"].permute(1, 2, 0).numpy())
                titles.append(f"{cat}: {item['name'][:18]}")
            if "points" in show:
                cells.append(("points", item["points"].numpy(), item.get("normals", None)))
                titles.append(f"{cat}: {item['name'][:18]}")
    ncols = per_category * sum(s in show for s in ("image", "points")) if len(show) > 1 else per_category
    return plot_grid(cells, titles, ncols=ncols)


def contact_sheet(category, cache=None, root=None, ncols=3):
    """Per-category sheet for checking canonical pose: canonical view render, cached render 00, cached cloud."""
    from . import formats, render
    from .dataset import ShapeNetDataset
    from .meshes import load_mesh

    cells, titles = [], []
    for split in ("train", "test"):
        ds = ShapeNetDataset(cache, split=split, categories=[category], n_points=2000, normalization="BoundingBox")
        for i, r in enumerate(ds.records):
            V, F = ds.raw_mesh(i)
            colors = load_mesh(r.mesh).colors
            image = render.render_views(V, F, colors, views=[(30, 25)])[0][0]
            item = ds[i]
            cells += [image, formats.read_render(r.image_dir, 0) if r.image_dir else np.ones((8, 8, 3)),
                      ("points", item["points"].numpy(), item["normals"].numpy())]
            titles += [f"{r.name[:26]} ({split})", "cached render 00", "cached scan, front-left"]
    return plot_grid(cells, titles, ncols=ncols * 3, cell_size=1.8)


def main(argv=None):
    import matplotlib

    matplotlib.use("Agg")
    from .objects import list_objects, preprocess_objects
    from .paths import atomic_write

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
