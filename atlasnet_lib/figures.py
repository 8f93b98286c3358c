"""Static pictures for the notebooks: ray-cast renders of generated meshes and grids of images (matplotlib).

Renders use the data module's headless ray caster (embree through trimesh), so they look the same on a laptop, in
CI and on GitHub, and need no OpenGL.
"""

from __future__ import annotations

import numpy as np

__all__ = ["render_mesh", "render_points", "image_grid"]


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


def render_points(points, colors=None, azimuth: float = 30.0, elevation: float = 25.0, size: int = 220,
                  radius: int = 1) -> np.ndarray:
    """RGBA uint8 image of a point cloud seen by the same camera as :func:`render_mesh` (so the two line up in a
    figure): perspective projection, painter's order (far points first), discs of ``radius`` pixels, coloured by
    ``colors`` [n, 3] in 0..1 or else by depth."""
    from .data.render import FOV_DEGREES, camera_frame

    P = np.asarray(points, np.float64)[:, :3]
    center = (P.max(0) + P.min(0)) / 2
    P = (P - center) / max(np.linalg.norm(P - center, axis=1).max(), 1e-12)
    eye, forward, right, up = camera_frame(azimuth, elevation)
    rel = P - eye
    depth = rel @ forward
    half = np.tan(np.deg2rad(FOV_DEGREES) / 2)
    x = (rel @ right) / depth / half  # in [-1, 1] inside the frame
    y = (rel @ up) / depth / half
    col = np.clip(((x + 1) / 2 * size).astype(int), 0, size - 1)
    row = np.clip(((1 - y) / 2 * size).astype(int), 0, size - 1)
    if colors is None:
        import matplotlib

        t = (depth - depth.min()) / max(np.ptp(depth), 1e-12)
        rgb = matplotlib.colormaps["viridis"](1 - t)[:, :3]
    else:
        rgb = np.asarray(colors, np.float64)[:, :3]
        rgb = rgb / 255.0 if rgb.max() > 1.0 else rgb
    image = np.ones((size, size, 4))
    image[..., 3] = 0.0
    offsets = [(dr, dc) for dr in range(-radius, radius + 1) for dc in range(-radius, radius + 1)
               if dr * dr + dc * dc <= radius * radius + radius]
    r = np.concatenate([np.clip(row + dr, 0, size - 1) for dr, _ in offsets])
    c = np.concatenate([np.clip(col + dc, 0, size - 1) for _, dc in offsets])
    d = np.tile(depth, len(offsets))
    order = np.argsort(-d, kind="stable")  # far first: with repeated pixels numpy keeps the last (nearest) write
    image[r[order], c[order], :3] = np.tile(rgb, (len(offsets), 1))[order]
    image[r[order], c[order], 3] = 1.0
    return (image * 255 + 0.5).astype(np.uint8)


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
