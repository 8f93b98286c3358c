"""Every picture of the project: one camera and light (:mod:`.camera`), the ray-caster (:mod:`.raycast`, also the
single-view training renders; its rays, :mod:`.rays`, serve the virtual scanner and the Poisson route too),
matplotlib 3D panels in the same frame and views (:mod:`.mpl`), flat UV layouts (:mod:`.uv`), image grids
(:mod:`.grid`). The k3d viewer (:mod:`atlasnet_lib.viewer`) places its camera and draws its static pictures with
these.

    from atlasnet_lib.viz import image_grid, render_mesh, render_points
    fig = image_grid([render_mesh(V, F, patch_colors(ids)), render_points(points)], ["mesh", "points"])

Views are (azimuth, elevation) in degrees, the same for every renderer; the frame is +Y up and right-handed, and no
renderer mirrors it (``tests/test_viz.py`` checks each one on an asymmetric shape).
"""

from .camera import AZIMUTH, ELEVATION, camera_frame, shade, view_direction
from .colors import checker_colors
from .grid import crop, image_grid, mosaic
from .mpl import draw_mesh, draw_points, frame, set_view, to_axes
from .raycast import render_mesh, render_points, render_textured, render_views
from .uv import draw_uv

__all__ = [
    "AZIMUTH",
    "ELEVATION",
    "camera_frame",
    "view_direction",
    "shade",
    "render_mesh",
    "render_points",
    "render_textured",
    "render_views",
    "draw_mesh",
    "draw_points",
    "frame",
    "set_view",
    "to_axes",
    "image_grid",
    "mosaic",
    "crop",
    "checker_colors",
    "draw_uv",
]
