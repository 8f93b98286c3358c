"""Ray-cast pictures of meshes (flat colours, per-face colours or a texture) and splatted point clouds, with the
camera and light of :mod:`atlasnet_lib.viz.camera`; no OpenGL, so it runs headless on any CPU-only machine.

The same code makes the training images of single-view reconstruction: 137×137 RGBA renders in the 3D-R2N2 style.
3D-R2N2 (Choy et al. 2016) rendered each ShapeNet model 24 times with random azimuth, elevation in [25°, 30°] and
a 25° field of view, writing ``rendering/00.png..23.png`` and one line per view
``azimuth elevation in_plane_rotation distance_ratio field_of_view`` in ``rendering_metadata.txt``
(:func:`render_views`, :func:`metadata_lines`). We keep that layout; the distance is fixed (in units of the
shape's bounding radius) so the object is centred and fully in frame. Changing :func:`render_view` or
:func:`~atlasnet_lib.viz.camera.shade` changes those images, which the single-view checkpoints were trained on.

Every picture is of the shape centred on its bounding box and scaled into the unit ball (:func:`unit_ball`).
"""

from __future__ import annotations

import numpy as np

from .. import checks
from .camera import AZIMUTH, DISTANCE, ELEVATION, FOV_DEGREES, camera_frame, shade
from .rays import as_trimesh, first_hits

__all__ = [
    "IMAGE_SIZE",
    "N_VIEWS",
    "ELEVATION_RANGE",
    "unit_ball",
    "rgb01",
    "vertex_to_face_colors",
    "camera_rays",
    "render_view",
    "composite",
    "render_views",
    "render_mesh",
    "render_textured",
    "render_points",
    "random_views",
    "metadata_lines",
]

IMAGE_SIZE = 137
N_VIEWS = 24
ELEVATION_RANGE = (25.0, 30.0)
DEFAULT_GREY = np.array([0.8, 0.8, 0.8], np.float32)  # Blender's default material grey, for uncoloured models


def unit_ball(V) -> np.ndarray:
    """``V`` centred on its bounding box and scaled so its farthest vertex is at distance 1."""
    V = np.asarray(V, np.float64)
    center = (V.max(0) + V.min(0)) / 2
    return (V - center) / max(np.linalg.norm(V - center, axis=1).max(), 1e-12)


def rgb01(colors, n: int, name: str) -> np.ndarray:
    """``colors`` [n, 3|4] as float64 RGB in [0, 1]: integers are read as 0..255, floats must lie in [0, 1]."""
    c = np.asarray(colors)
    if c.ndim != 2 or c.shape[0] != n or c.shape[1] not in (3, 4):
        raise checks.InputError(f"{name} must be [{n}, 3] or [{n}, 4] colours, got shape {list(c.shape)}")
    if np.issubdtype(c.dtype, np.integer):
        return c[:, :3] / 255.0
    c = c[:, :3].astype(np.float64)
    if not np.isfinite(c).all() or c.min() < -1e-6 or c.max() > 1 + 1e-6:
        raise checks.InputError(
            f"{name}: float colours must lie in [0, 1] (integers are read as 0..255), "
            f"got range [{np.nanmin(c):.3g}, {np.nanmax(c):.3g}]"
        )
    return c


def vertex_to_face_colors(F, vertex_colors):
    """One colour per face: the colour two of its vertices share, else the first vertex's.

    The object set welds vertices where materials meet, so a vertex keeps only one of the neighbouring
    colours; interpolating would bleed colours across material borders, the majority vote does not.
    """
    if vertex_colors is None:
        return np.tile(DEFAULT_GREY, (len(F), 1))
    c = np.asarray(vertex_colors, np.float32)[F]  # (m, 3 verts, rgb)
    same12 = np.all(np.isclose(c[:, 1], c[:, 2]), axis=1)
    out = c[:, 0].copy()
    out[same12] = c[same12, 1]
    return out


def camera_rays(azimuth_deg, elevation_deg, size=IMAGE_SIZE, supersample=2, distance=DISTANCE, fov_deg=FOV_DEGREES):
    """The rays of a pinhole camera looking at the origin from the view (azimuth, elevation).

    Args:
        azimuth_deg, elevation_deg: the view, in degrees.
        size: image side, in pixels.
        supersample: rays per pixel side.
        distance: the camera's distance from the origin.
        fov_deg: the field of view, in degrees.

    Returns:
        (origins float64 [R, 3], unit directions float64 [R, 3], eye [3]), R = (size * supersample)^2 in row-major
        pixel order, rows top to bottom.
    """
    eye, forward, right, up = camera_frame(azimuth_deg, elevation_deg, distance)
    n = size * supersample
    half = np.tan(np.deg2rad(fov_deg) / 2)
    s = (np.arange(n) + 0.5) / n * 2 - 1  # pixel centres in [-1, 1]
    u, v = np.meshgrid(s * half, -s * half)  # v: +1 at the top row
    d = forward + u[..., None] * right + v[..., None] * up
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.broadcast_to(eye, d.shape).reshape(-1, 3), d.reshape(-1, 3), eye


def render_view(mesh, colors_per_face, azimuth_deg, elevation_deg, size=IMAGE_SIZE, supersample=2):
    """One RGBA uint8 image [size, size, 4] of a trimesh already scaled into the unit ball, shaded by
    :func:`~atlasnet_lib.viz.camera.shade`: the picture of every renderer here.

    Args:
        mesh: a ``trimesh.Trimesh`` (:func:`~atlasnet_lib.viz.rays.as_trimesh` of :func:`unit_ball`).
        colors_per_face: float RGB [m, 3] in [0, 1].
        azimuth_deg, elevation_deg: the view, in degrees.
        size: image side, in pixels.
        supersample: rays per pixel side (anti-aliasing).
    """
    origins, dirs, eye = camera_rays(azimuth_deg, elevation_deg, size, supersample)
    hit, tri, _ = first_hits(mesh, origins, dirs)
    rgb = np.ones((len(dirs), 3), np.float32)
    if hit.any():
        normals = mesh.face_normals[tri[hit]]
        rgb[hit] = np.clip(colors_per_face[tri[hit]] * shade(normals, dirs[hit])[:, None], 0, 1)
    return composite(rgb, hit.astype(np.float32), size, supersample)


def composite(rgb, alpha, size, supersample):
    """Supersampled ray colours [(size*s)^2, 3] and coverage [(size*s)^2] -> RGBA uint8 (size, size, 4).

    Averages premultiplied colour over coverage, so edges are anti-aliased without a halo."""
    premult = (rgb * alpha[:, None]).reshape(size, supersample, size, supersample, 3).mean((1, 3))
    cover = alpha.reshape(size, supersample, size, supersample).mean((1, 3))
    color = np.where(cover[..., None] > 0, premult / np.maximum(cover[..., None], 1e-8), 1.0)
    image = np.concatenate([color, cover[..., None]], axis=-1)
    return (np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8)


def random_views(n_views=N_VIEWS, seed=0):
    """(azimuth, elevation) pairs as 3D-R2N2 drew them: azimuth uniform in [0, 360), elevation in [25, 30]."""
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(0, 360, n_views), rng.uniform(*ELEVATION_RANGE, n_views)], axis=1)


def render_views(V, F, vertex_colors=None, n_views=N_VIEWS, size=IMAGE_SIZE, seed=0, views=None):
    """The training renders of a mesh, after :func:`unit_ball`, from 3D-R2N2's random views.

    Args:
        V: vertices [n, 3].
        F: triangles [m, 3].
        vertex_colors: float RGB [n, 3] in [0, 1], or None for grey.
        n_views: how many views (when ``views`` is None).
        size: image side, in pixels.
        seed: seed of the views (:func:`random_views`).
        views: [k, 2] (azimuth, elevation) in degrees instead of random ones.

    Returns:
        (images uint8 [k, size, size, 4], views float64 [k, 2] of azimuth / elevation in degrees), k = ``n_views``
        or ``len(views)``.
    """
    mesh = as_trimesh(unit_ball(V), F)
    colors = vertex_to_face_colors(F, vertex_colors)
    views = random_views(n_views, seed) if views is None else np.asarray(views, float)
    images = np.stack([render_view(mesh, colors, az, el, size) for az, el in views])
    return images, views


def metadata_lines(views, distance=DISTANCE, fov_deg=FOV_DEGREES):
    """The text of ``rendering_metadata.txt`` for ``views`` ([(azimuth, elevation)] in degrees): one row per view,
    ``azimuth elevation in-plane-rotation distance field-of-view``, 3D-R2N2's columns."""
    return "".join(f"{az:.6f} {el:.6f} 0 {distance:.6f} {fov_deg:.1f}\n" for az, el in views)


def render_mesh(
    V,
    F,
    vertex_colors=None,
    face_colors=None,
    azimuth: float = AZIMUTH,
    elevation: float = ELEVATION,
    size: int = 220,
    supersample: int = 2,
) -> np.ndarray:
    """RGBA uint8 image [size, size, 4] of a mesh, after :func:`unit_ball`.

    Args:
        V: vertices [n, 3] in the data frame.
        F: triangles [m, 3].
        vertex_colors: [n, 3|4] (each face takes the colour two of its vertices share), or None.
        face_colors: [m, 3|4], or None; not both. Colours are uint8 0..255 or floats in [0, 1]; neither: grey.
        azimuth, elevation: the view, in degrees.
        size: image side, in pixels.
        supersample: rays per pixel side (anti-aliasing).
    """
    V, F = checks.mesh(V, F, "render_mesh")
    if vertex_colors is not None and face_colors is not None:
        raise checks.InputError("render_mesh: give vertex_colors or face_colors, not both")
    if face_colors is not None:
        colors = rgb01(face_colors, len(F), "render_mesh: face_colors").astype(np.float32)
    else:
        colors = vertex_to_face_colors(
            F, None if vertex_colors is None else rgb01(vertex_colors, len(V), "render_mesh: vertex_colors")
        )
    return render_view(as_trimesh(unit_ball(V), F), colors, azimuth, elevation, size, supersample)


def render_textured(
    V, F, UV, image, azimuth: float = AZIMUTH, elevation: float = ELEVATION, size: int = 320, supersample: int = 2
) -> np.ndarray:
    """RGBA uint8 image [size, size, 4] of a textured mesh, after :func:`unit_ball`: the UV of each hit is
    interpolated from its triangle's barycentrics and looked up in ``image`` (nearest texel, as trimesh does), then
    shaded as :func:`render_view` shades a face colour.

    Args:
        V: vertices [n, 3].
        F: triangles [m, 3].
        UV: texture coordinates [n, 2], one per vertex.
        image: the texture, a PIL image.
        azimuth, elevation: the view, in degrees.
        size: image side, in pixels.
        supersample: rays per pixel side.
    """
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    V, F = checks.mesh(V, F, "render_textured")
    UV = checks.points(UV, "render_textured: UV", dims=2)
    if len(UV) != len(V):
        raise checks.InputError(f"render_textured: UV has {len(UV)} rows for {len(V)} vertices")
    mesh = as_trimesh(unit_ball(V), F)
    origins, dirs, _ = camera_rays(azimuth, elevation, size, supersample)
    hit, tri, points = first_hits(mesh, origins, dirs)
    rgb = np.ones((len(dirs), 3))
    if hit.any():
        t = tri[hit]
        bary = trimesh.triangles.points_to_barycentric(mesh.triangles[t], points[hit])
        uv = np.einsum("ij,ijk->ik", bary, UV[F[t]])
        texel = trimesh.visual.color.uv_to_color(uv, image)[:, :3] / 255.0
        rgb[hit] = np.clip(texel * shade(mesh.face_normals[t], dirs[hit])[:, None], 0, 1)
    return composite(rgb, hit.astype(np.float64), size, supersample)


def render_points(
    points, colors=None, azimuth: float = AZIMUTH, elevation: float = ELEVATION, size: int = 220, radius: int = 1
) -> np.ndarray:
    """RGBA uint8 image [size, size, 4] of a point cloud seen by the same camera as :func:`render_mesh` (so the two
    line up in a figure): after :func:`unit_ball`, perspective projection, painter's order (far points first).

    Args:
        points: [n, 3] (extra columns, e.g. normals, are ignored).
        colors: [n, 3|4], uint8 0..255 or floats in [0, 1]; None: coloured by depth (viridis).
        azimuth, elevation: the view, in degrees.
        size: image side, in pixels.
        radius: each point is a disc of this radius, in pixels.
    """
    P = unit_ball(checks.points(points, "render_points: points", extra_columns=True))
    eye, forward, right, up = camera_frame(azimuth, elevation)
    rel = P - eye
    depth = rel @ forward
    half = np.tan(np.deg2rad(FOV_DEGREES) / 2)
    x = (rel @ right) / depth / half  # in [-1, 1] inside the frame
    y = (rel @ up) / depth / half
    col = np.clip(((x + 1) / 2 * size).astype(int), 0, size - 1)
    row = np.clip(((1 - y) / 2 * size).astype(int), 0, size - 1)
    if colors is None:
        # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
        import matplotlib

        t = (depth - depth.min()) / max(np.ptp(depth), 1e-12)
        rgb = matplotlib.colormaps["viridis"](1 - t)[:, :3]
    else:
        rgb = rgb01(colors, len(P), "render_points: colors")
    image = np.ones((size, size, 4))
    image[..., 3] = 0.0
    offsets = [
        (dr, dc)
        for dr in range(-radius, radius + 1)
        for dc in range(-radius, radius + 1)
        if dr * dr + dc * dc <= radius * radius + radius
    ]
    r = np.concatenate([np.clip(row + dr, 0, size - 1) for dr, _ in offsets])
    c = np.concatenate([np.clip(col + dc, 0, size - 1) for _, dc in offsets])
    d = np.tile(depth, len(offsets))
    order = np.argsort(-d, kind="stable")  # far first: with repeated pixels numpy keeps the last (nearest) write
    image[r[order], c[order], :3] = np.tile(rgb, (len(offsets), 1))[order]
    image[r[order], c[order], 3] = 1.0
    return (image * 255 + 0.5).astype(np.uint8)
