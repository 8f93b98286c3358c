"""Static pictures for the notebooks: ray-cast renders of generated meshes and grids of images (matplotlib).

Renders use the data module's headless ray caster (embree through trimesh), so they look the same on a laptop, in
CI and on GitHub, and need no OpenGL.
"""

from __future__ import annotations

import numpy as np

__all__ = ["render_mesh", "image_grid"]


def render_mesh(V, F, vertex_colors=None, azimuth: float = 30.0, elevation: float = 25.0, size: int = 220
                ) -> np.ndarray:
    """RGBA uint8 image of a mesh (Y up, front -Z; centred and scaled to fit); ``vertex_colors`` [n, 3|4] in
    0..1 or 0..255, or None for grey. Azimuth 30, elevation 25 shows the front from the left, as the renders."""
    from .data.render import render_views

    colors = None
    if vertex_colors is not None:
        colors = np.asarray(vertex_colors)[:, :3].astype(np.float32)
        if colors.max() > 1.0:
            colors = colors / 255.0
    images, _ = render_views(np.asarray(V, np.float64), np.asarray(F), colors, size=size,
                             views=[(azimuth, elevation)])
    return images[0]


def image_grid(images, titles=None, ncols: int = 5, cell: float = 2.2, row_labels=None, suptitle: str | None = None):
    """A matplotlib figure with one image per cell (row-major); ``row_labels`` name each row on the left."""
    import matplotlib.pyplot as plt

    n = len(images)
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
