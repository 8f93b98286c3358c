"""Images side by side: a titled matplotlib grid of pictures (:func:`image_grid`), the same pictures tiled into one
array (:func:`mosaic`), and the trim that lets a shape fill its cell (:func:`crop`)."""

from __future__ import annotations

import numpy as np

__all__ = ["image_grid", "mosaic", "crop"]


def image_grid(images, titles=None, ncols: int = 5, cell: float = 2.2, row_labels=None, suptitle: str | None = None):
    """A matplotlib figure with one image per cell, row-major, axes hidden.

    Args:
        images: the pictures (anything ``imshow`` takes: [h, w, 3|4] arrays).
        titles: one title per image, or None.
        ncols: cells per row.
        cell: the size of a cell, in inches.
        row_labels: one label per row, written on its left, or None.
        suptitle: the figure's title, or None.

    Returns:
        The ``matplotlib.figure.Figure`` (a pyplot figure: close it when done).
    """
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    import matplotlib.pyplot as plt

    n = len(images)
    if titles is not None and len(titles) != n:
        raise ValueError(f"image_grid: {len(titles)} titles for {n} images")
    nrows = max(1, -(-n // ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(cell * ncols, cell * nrows), squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        ax.set_xticks([]), ax.set_yticks([])
        for spine in ax.spines.values():
            spine.set_visible(False)
        if k < n:
            ax.imshow(images[k])
            if titles is not None:
                ax.set_title(titles[k], fontsize=8)
    if row_labels is not None:
        for r, label in enumerate(row_labels):
            axes[r, 0].set_ylabel(label, fontsize=9)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    return fig


def mosaic(images, ncols: int | None = None, gap: int = 2, fill: float = 1.0) -> np.ndarray:
    """Equal-sized images [K, rows, cols, channels] tiled row-major into one array, ``gap`` pixels of ``fill``
    (white for float images) between them; ``ncols`` defaults to a near-square grid."""
    images = np.asarray(images)
    if images.ndim != 4:
        raise ValueError(f"mosaic: images must be [K, rows, cols, channels], got shape {list(images.shape)}")
    K, r, c, ch = images.shape
    ncols = ncols or int(np.ceil(np.sqrt(K)))
    nrows = max(1, -(-K // ncols))
    out = np.full((nrows * (r + gap) - gap, ncols * (c + gap) - gap, ch), fill, dtype=images.dtype)
    for k in range(K):
        i, j = divmod(k, ncols)
        out[i * (r + gap) : i * (r + gap) + r, j * (c + gap) : j * (c + gap) + c] = images[k]
    return out


def crop(image, pad: int = 4) -> np.ndarray:
    """``image`` cut to its content plus ``pad`` pixels: the covered pixels of an RGBA render (alpha > 0), the
    non-white ones of an RGB picture. An image with no content is returned as it is."""
    image = np.asarray(image)
    ink = image[..., 3] > 0 if image.shape[-1] == 4 else image[..., :3].min(-1) < 250
    if not ink.any():
        return image
    rows, cols = np.flatnonzero(ink.any(1)), np.flatnonzero(ink.any(0))
    return image[max(rows[0] - pad, 0) : rows[-1] + pad + 1, max(cols[0] - pad, 0) : cols[-1] + pad + 1]
