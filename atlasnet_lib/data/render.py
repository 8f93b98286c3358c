"""137×137 RGBA renders in the 3D-R2N2 style, made by ray casting (no OpenGL, so it runs headless on CPU).

3D-R2N2 (Choy et al. 2016) rendered each ShapeNet model 24 times with random azimuth, elevation in
[25°, 30°] and a 25° field of view, writing ``rendering/00.png..23.png`` and one line per view
``azimuth elevation in_plane_rotation distance_ratio field_of_view`` in ``rendering_metadata.txt``.
We keep that layout; the distance is fixed (in units of the shape's bounding radius) so the object is centred
and fully in frame.

Camera convention (shape already in canonical pose, Y up, front towards -Z): the camera sits at
``distance * (sin(az) cos(el), sin(el), -cos(az) cos(el))`` looking at the origin, so azimuth 0 looks at the
object's front and azimuth grows counter-clockwise seen from above.
"""
from __future__ import annotations

import numpy as np

from .rays import as_trimesh, first_hits

IMAGE_SIZE = 137
N_VIEWS = 24
FOV_DEGREES = 25.0
ELEVATION_RANGE = (25.0, 30.0)
# The unit bounding sphere just fits the 25° cone at 1/sin(12.5°) = 4.62; 5% margin keeps edges off the border.
DISTANCE = 1.05 / np.sin(np.deg2rad(FOV_DEGREES / 2))
DEFAULT_GREY = np.array([0.8, 0.8, 0.8], np.float32)  # Blender's default material grey, for uncoloured models


def face_colors(F, vertex_colors):
    """One colour per face: the colour two of its vertices share, else the first vertex's.

    The object set welds vertices where materials meet, so a vertex keeps only one of the neighbouring
    colours; interpolating would bleed colours across material borders, the majority vote does not.
    """
    if vertex_colors is None:
        return np.tile(DEFAULT_GREY, (len(F), 1))
    c = np.asarray(vertex_colors, np.float32)[F]           # (m, 3 verts, rgb)
    same12 = np.all(np.isclose(c[:, 1], c[:, 2]), axis=1)
    out = c[:, 0].copy()
    out[same12] = c[same12, 1]
    return out


def camera_frame(azimuth_deg, elevation_deg, distance=DISTANCE):
    """The camera's position and its forward / right / up unit vectors, looking at the origin with Y up."""
    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    eye = distance * np.array([np.sin(az) * np.cos(el), np.sin(el), -np.cos(az) * np.cos(el)])
    forward = -eye / np.linalg.norm(eye)
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    return eye, forward, right, np.cross(right, forward)


def camera_rays(azimuth_deg, elevation_deg, size=IMAGE_SIZE, supersample=2, distance=DISTANCE, fov_deg=FOV_DEGREES):
    """Ray origins and unit directions for a pinhole camera looking at the origin; rows go top to bottom."""
    eye, forward, right, up = camera_frame(azimuth_deg, elevation_deg, distance)
    n = size * supersample
    half = np.tan(np.deg2rad(fov_deg) / 2)
    s = (np.arange(n) + 0.5) / n * 2 - 1                    # pixel centres in [-1, 1]
    u, v = np.meshgrid(s * half, -s * half)                 # v: +1 at the top row
    d = forward + u[..., None] * right + v[..., None] * up
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.broadcast_to(eye, d.shape).reshape(-1, 3), d.reshape(-1, 3), eye


def render_view(mesh, colors_per_face, azimuth_deg, elevation_deg, size=IMAGE_SIZE, supersample=2):
    """One RGBA uint8 image (size, size, 4) of a trimesh already scaled into the unit ball.

    Shading is Lambertian with a head light and a fixed key light; |n·l| instead of max(n·l, 0) because
    half the object set is not watertight and its triangle winding is not consistent.
    """
    origins, dirs, eye = camera_rays(azimuth_deg, elevation_deg, size, supersample)
    hit, tri, _ = first_hits(mesh, origins, dirs)
    rgb = np.ones((len(dirs), 3), np.float32)
    if hit.any():
        normals = mesh.face_normals[tri[hit]]
        key = np.array([0.4, 1.0, -0.6]) / np.linalg.norm([0.4, 1.0, -0.6])
        head = np.abs(np.einsum("ij,ij->i", normals, dirs[hit]))
        shade = 0.30 + 0.45 * head + 0.35 * np.abs(normals @ key)
        rgb[hit] = np.clip(colors_per_face[tri[hit]] * shade[:, None], 0, 1)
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
    """Render a mesh from random views; the mesh is centred on its bounding box and scaled to unit radius
    first. Returns (images uint8 [n_views, size, size, 4], views float [n_views, 2] of azimuth/elevation)."""
    V = np.asarray(V, np.float64)
    center = (V.max(0) + V.min(0)) / 2
    radius = np.linalg.norm(V - center, axis=1).max()
    mesh = as_trimesh((V - center) / radius, F)
    colors = face_colors(F, vertex_colors)
    views = random_views(n_views, seed) if views is None else np.asarray(views, float)
    images = np.stack([render_view(mesh, colors, az, el, size) for az, el in views])
    return images, views


def metadata_lines(views, distance=DISTANCE, fov_deg=FOV_DEGREES):
    """rendering_metadata.txt rows: azimuth elevation in-plane-rotation distance field-of-view."""
    return "".join(f"{az:.6f} {el:.6f} 0 {distance:.6f} {fov_deg:.1f}\n" for az, el in views)
