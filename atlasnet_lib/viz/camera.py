"""The one camera and the one light of every renderer here: the ray-caster, the matplotlib 3D helpers and the k3d
viewer all place the camera by the same (azimuth, elevation) and shade by the same formula.

Frame: the data's, right-handed, +Y up. Objects are in ShapeNetCore's canonical pose, front towards -Z; bodies in
FAUST's, front towards +Z. The camera sits at ``distance * (sin(az) cos(el), sin(el), -cos(az) cos(el))`` looking
at the origin with +Y up: azimuth 0 looks at an object's front, 90 at its +X side, 180 at its back (a body's front).
Seen from above (+Y), the camera moves clockwise as the azimuth grows (a rotation by -azimuth about +Y).

Every view is a rotation of the frame, never a reflection: seen from azimuth 180, elevation 0 (+Z pointing at the
viewer), +X points right and +Y up on the screen, as in a right-handed frame drawn on paper.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = [
    "AZIMUTH",
    "ELEVATION",
    "FOV_DEGREES",
    "DISTANCE",
    "KEY_LIGHT",
    "camera_frame",
    "view_direction",
    "project",
    "shade",
]

AZIMUTH, ELEVATION = 30.0, 25.0  # the default view: an object's front, three-quarter, from a little above
FOV_DEGREES = 25.0  # 3D-R2N2's field of view
# The unit bounding sphere just fits the 25° cone at 1/sin(12.5°) = 4.62; 5% margin keeps edges off the border.
DISTANCE = 1.05 / np.sin(np.deg2rad(FOV_DEGREES / 2))
# A key light above, at the front and to the +X side, fixed in the data frame (so it does not turn with the camera).
KEY_LIGHT = np.array([0.4, 1.0, -0.6]) / np.linalg.norm([0.4, 1.0, -0.6])


def camera_frame(azimuth_deg, elevation_deg, distance=DISTANCE):
    """The camera of the view (azimuth, elevation), in degrees, at ``distance`` from the origin, looking at it
    with +Y up: (eye, forward, right, up), each float64 [3] in the data frame, the last three unit vectors."""
    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    eye = distance * np.array([np.sin(az) * np.cos(el), np.sin(el), -np.cos(az) * np.cos(el)])
    forward = -eye / np.linalg.norm(eye)
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    return eye, forward, right, np.cross(right, forward)


def view_direction(azimuth_deg, elevation_deg) -> np.ndarray:
    """The unit vector from the target towards the camera of the view (azimuth, elevation)."""
    return -camera_frame(azimuth_deg, elevation_deg, 1.0)[1]


def project(points, azimuth: float, elevation: float, distance: float = DISTANCE, fov_deg: float = FOV_DEGREES):
    """Image coordinates of points under the renders' pinhole camera (:func:`atlasnet_lib.viz.raycast.camera_rays`).

    Args:
        points: [..., N, 3] in the render frame (the shape after :func:`~atlasnet_lib.viz.raycast.unit_ball`), an
            array or a tensor (a tensor keeps its gradient, e.g. for a silhouette fit).
        azimuth, elevation: the view, in degrees.
        distance: the camera's distance from the origin.
        fov_deg: the field of view, in degrees.

    Returns:
        [..., N, 2] (u to the right, v up; the image spans [-1, 1] in both), of the type of ``points``.
    """
    tensor = torch.is_tensor(points)  # tensors keep their gradient (the silhouette fit); arrays come back as arrays
    points = torch.as_tensor(points)
    eye, forward, right, up = (
        torch.as_tensor(np.asarray(a), dtype=points.dtype, device=points.device)
        for a in camera_frame(azimuth, elevation, distance)
    )
    d = points - eye
    scale = (d @ forward).clamp_min(1e-6) * float(np.tan(np.deg2rad(fov_deg) / 2))
    uv = torch.stack([(d @ right) / scale, (d @ up) / scale], -1)
    return uv if tensor else uv.numpy()


def shade(normals, view_dirs) -> np.ndarray:
    """Brightness factor per face, float64 [m] in [0.30, 1.10]: ambient, a head light along the view and the fixed
    :data:`KEY_LIGHT`.

    Args:
        normals: [m, 3] unit face normals.
        view_dirs: [m, 3] (one per ray) or [3] (one camera direction), unit vectors.

    |n·l| instead of max(n·l, 0): half the object set is not watertight, its triangle winding is not consistent,
    and AtlasNet's patches have no outside at all, so every face is lit from both sides."""
    normals = np.asarray(normals)
    view_dirs = np.broadcast_to(view_dirs, normals.shape)
    head = np.abs(np.einsum("ij,ij->i", normals, view_dirs))
    return 0.30 + 0.45 * head + 0.35 * np.abs(normals @ KEY_LIGHT)
