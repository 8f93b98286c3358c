"""atlasnet_lib.viz: every renderer keeps the frame's handedness (no mirror images), the ray-caster's training
renders stay what the single-view checkpoints were trained on, and the image grids tile in order."""

import io
import itertools

import matplotlib
import numpy as np
import pytest
import trimesh
from PIL import Image

matplotlib.use("Agg")

from atlasnet_lib import viz  # noqa: E402
from atlasnet_lib.viz import camera, raycast  # noqa: E402

ARMS = {"x": (0.9, 0.1, 0.1), "y": (0.1, 0.8, 0.1), "z": (0.1, 0.2, 0.9)}  # red +X, green +Y, blue +Z
AXIS = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}
# Z points at the viewer (azimuth 180), seen a little from the left and above so that the Z arm shows as a segment.
FRONT_Z = (200.0, 20.0)
VIEWS = [FRONT_Z, (30.0, 25.0), (120.0, 30.0), (300.0, 15.0)]


def _arms():
    """Three thin boxes from near the origin along +X, +Y, +Z, one colour each: (V, F, vertex colours)."""
    parts = []
    for name, axis in AXIS.items():
        box = trimesh.creation.box(extents=np.where(axis > 0, 0.9, 0.14))
        box.apply_translation(axis * 0.55)
        parts.append((np.asarray(box.vertices), np.asarray(box.faces), name))
    V, F, C, offset = [], [], [], 0
    for v, f, name in parts:
        V.append(v), F.append(f + offset), C.append(np.tile(ARMS[name], (len(v), 1)))
        offset += len(v)
    return np.concatenate(V), np.concatenate(F), np.concatenate(C)


def _arm_points(n=3000, seed=0):
    V, F, C = _arms()
    mesh = trimesh.Trimesh(V, F, process=False)
    points, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return points, C[F[face, 0]]


def _centroids(image):
    """(column, row) of the pixels of each arm's colour in an RGB(A) image."""
    rgb = np.asarray(image)[..., :3].astype(float)
    out = {}
    for name, colour in ARMS.items():
        k = int(np.argmax(colour))
        others = [c for c in range(3) if c != k]
        mask = (rgb[..., k] > 40) & (rgb[..., k] > 1.5 * rgb[..., others].max(-1))
        assert mask.sum() >= 5, f"arm {name} not visible"
        rows, cols = np.nonzero(mask)
        out[name] = np.array([cols.mean(), rows.mean()])
    return out


def _assert_handedness(centroids, view):
    """The arms sit on the screen where the project's camera (viz.camera.camera_frame) puts them; for FRONT_Z
    (+Z towards the viewer) that is, by the right-hand rule: +X to the right of +Z and +Y above both."""
    _, _, right, up = camera.camera_frame(*view)
    checked = 0
    for a, b in itertools.combinations(AXIS, 2):
        d = 0.55 * (AXIS[a] - AXIS[b])
        if abs(d @ right) > 0.2:
            assert np.sign(centroids[a][0] - centroids[b][0]) == np.sign(d @ right), (view, a, b, "left/right")
            checked += 1
        if abs(d @ up) > 0.2:  # image rows grow downwards
            assert np.sign(centroids[b][1] - centroids[a][1]) == np.sign(d @ up), (view, a, b, "up/down")
            checked += 1
    assert checked >= 2, view
    if view == FRONT_Z:
        c = centroids
        assert c["x"][0] > c["z"][0] and c["x"][0] > c["y"][0]
        assert c["y"][1] < c["x"][1] and c["y"][1] < c["z"][1]


def _figure_pixels(draw):
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(4, 4), dpi=80)
    ax = fig.add_subplot(projection="3d")
    draw(ax)
    viz.frame(ax, 1.0)
    fig.canvas.draw()
    pixels = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return pixels


def _png_pixels(png):
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def test_camera_frame_is_a_rotation_that_shows_x_right_when_z_faces_the_viewer():
    eye, forward, right, up = camera.camera_frame(180.0, 0.0)
    np.testing.assert_allclose(eye / np.linalg.norm(eye), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(right, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(up, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(camera.camera_frame(0.0, 0.0)[2], [-1, 0, 0], atol=1e-12)  # an object's front
    for az, el in [(30, 25), (123, -40), (271, 80)]:
        _, forward, right, up = camera.camera_frame(az, el)
        assert np.linalg.det(np.stack([right, up, -forward])) == pytest.approx(1.0)  # not a reflection
        np.testing.assert_allclose(camera.view_direction(az, el), -forward)


def test_matplotlib_axes_mapping_is_a_rotation_and_matches_the_camera():
    assert np.linalg.det(viz.mpl.TO_AXES) == pytest.approx(1.0)
    np.testing.assert_allclose(viz.to_axes([[0, 1, 0]]), [[0, 0, 1]])  # +Y up is matplotlib's +Z up
    import matplotlib.pyplot as plt

    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    for view in VIEWS:
        viz.set_view(ax, *view)
        a, e = np.deg2rad(ax.azim), np.deg2rad(ax.elev)
        mpl_eye = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])  # axes coordinates
        np.testing.assert_allclose(mpl_eye, viz.to_axes(camera.view_direction(*view)), atol=1e-12)
    plt.close(fig)


@pytest.mark.parametrize("view", VIEWS)
def test_ray_cast_mesh_keeps_handedness(view):
    V, F, C = _arms()
    _assert_handedness(_centroids(viz.render_mesh(V, F, C, azimuth=view[0], elevation=view[1], size=160)), view)


@pytest.mark.parametrize("view", VIEWS)
def test_ray_cast_points_keep_handedness(view):
    points, colors = _arm_points()
    image = viz.render_points(points, colors, azimuth=view[0], elevation=view[1], size=160)
    _assert_handedness(_centroids(image), view)


@pytest.mark.parametrize("view", VIEWS)
def test_ray_cast_texture_keeps_handedness(view):
    # one texture band per arm, every vertex of an arm at the centre of its band
    V, F, C = _arms()
    texture = np.zeros((4, 3, 3), np.uint8)
    for j, colour in enumerate(ARMS.values()):
        texture[:, j] = np.round(np.array(colour) * 255)
    band = np.array([list(ARMS.values()).index(tuple(c)) for c in C])
    UV = np.c_[(band + 0.5) / 3, np.full(len(V), 0.5)]
    image = viz.render_textured(V, F, UV, Image.fromarray(texture), azimuth=view[0], elevation=view[1], size=160)
    _assert_handedness(_centroids(image), view)


@pytest.mark.parametrize("view", VIEWS)
def test_matplotlib_mesh_keeps_handedness(view):
    V, F, C = _arms()
    pixels = _figure_pixels(lambda ax: viz.draw_mesh(ax, V, F, C, azimuth=view[0], elevation=view[1]))
    _assert_handedness(_centroids(pixels), view)


@pytest.mark.parametrize("view", VIEWS)
def test_matplotlib_points_keep_handedness(view):
    points, colors = _arm_points()
    pixels = _figure_pixels(lambda ax: viz.draw_points(ax, points, colors, size=4, azimuth=view[0], elevation=view[1]))
    _assert_handedness(_centroids(pixels), view)


@pytest.mark.parametrize("view", VIEWS)
def test_viewer_static_picture_keeps_handedness(view):
    from atlasnet_lib import viewer

    V, F, C = _arms()
    png = viewer.render_png(viewer.Shape(V, F, C), azimuth=view[0], elevation=view[1], size=(4, 4), dpi=80)
    _assert_handedness(_centroids(_png_pixels(png)), view)


@pytest.mark.parametrize("view", VIEWS)
def test_viewer_k3d_camera_keeps_handedness(view):
    # k3d (three.js) looks from camera[:3] at camera[3:6] with camera[6:9] up, screen right = forward x up
    pytest.importorskip("k3d")
    from atlasnet_lib import viewer

    V, F, C = _arms()
    cam = np.array(viewer.AtlasViewer(viewer.Shape(V, F, C), azimuth=view[0], elevation=view[1]).plot.camera)
    eye, target, up = cam[:3], cam[3:6], cam[6:9]
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    centroids = {}
    for name, axis in AXIS.items():
        rel = 0.55 * axis - eye
        depth = rel @ forward
        centroids[name] = np.array([rel @ right / depth, -(rel @ up) / depth])  # column right, row down
    _assert_handedness(centroids, view)


def test_viewer_row_of_shapes_runs_left_to_right_on_screen():
    from atlasnet_lib import viewer

    V, F, _ = _arms()
    first = viewer.Shape(V, F, np.tile(ARMS["x"], (len(V), 1)))
    second = viewer.Shape(V, F, np.tile(ARMS["z"], (len(V), 1)))
    for view in VIEWS:
        laid = viewer.side_by_side([first, second], direction=viewer.screen_right(*view))
        pixels = _png_pixels(viewer.render_png(laid, azimuth=view[0], elevation=view[1], size=(6, 3), dpi=60))
        rgb = pixels.astype(float)
        red = (rgb[..., 0] > 1.5 * rgb[..., 1:].max(-1)) & (rgb[..., 0] > 40)
        blue = (rgb[..., 2] > 1.5 * rgb[..., :2].max(-1)) & (rgb[..., 2] > 40)
        assert np.nonzero(red)[1].mean() < np.nonzero(blue)[1].mean(), view


def test_training_renders_and_figure_renders_are_one_code_path():
    V, F, C = _arms()
    images, _ = viz.render_views(V, F, C.astype(np.float32), views=[(30.0, 25.0), (200.0, 28.0)])
    for image, (az, el) in zip(images, [(30.0, 25.0), (200.0, 28.0)]):
        assert np.array_equal(image, viz.render_mesh(V, F, C, azimuth=az, elevation=el, size=raycast.IMAGE_SIZE))
    uint8 = viz.render_mesh(V, F, np.round(C * 255).astype(np.uint8), size=64)
    assert np.abs(uint8.astype(int) - viz.render_mesh(V, F, np.round(C * 255) / 255, size=64)).max() == 0


def test_textured_and_flat_renders_share_one_shading():
    V, F, _ = _arms()
    white = Image.new("RGB", (4, 4), (255, 255, 255))
    UV = np.full((len(V), 2), 0.5)
    textured = viz.render_textured(V, F, UV, white, 30.0, 25.0, size=64)
    flat = viz.render_mesh(V, F, face_colors=np.ones((len(F), 3)), azimuth=30.0, elevation=25.0, size=64)
    assert np.abs(textured.astype(int) - flat.astype(int)).max() <= 1


def test_cached_training_renders_are_what_the_ray_caster_draws(data_caches):
    # The single-view checkpoints were trained on these files: a change of camera or shading must not go unseen.
    from atlasnet_lib.data import formats, list_objects
    from atlasnet_lib.data.objects import _seed_of, canonical_mesh
    from atlasnet_lib.data.paths import data_root

    entry = list_objects()[0]
    mesh = canonical_mesh(data_root() / entry.file, entry.yaw_degrees, entry.scale)
    images, views = raycast.render_views(mesh.V, mesh.F, mesh.colors, seed=_seed_of(1, entry.shape_id))
    folder = formats.rendering_dir(data_caches, entry.synset, entry.shape_id)
    assert raycast.metadata_lines(views) == (folder / "rendering_metadata.txt").read_text()
    for k in (0, 7, 23):
        assert np.array_equal(images[k], formats.read_render(folder, k)), k


def test_render_points_paints_the_nearer_of_two_points_on_one_pixel():
    eye, forward, _, _ = camera.camera_frame(30.0, 25.0)
    # two points on the optical axis (the nearer one drawn first), plus two that fix the normalisation
    near, far = -0.3 * forward, 0.3 * forward
    points = np.array([near, far, [1.0, 1.0, 1.0], [-1.0, -1.0, -1.0]])
    colors = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0], [0, 1.0, 0]])
    img = viz.render_points(points, colors, size=101, radius=0)
    assert tuple(img[50, 50, :3]) == (255, 0, 0)
    assert img[..., 3].astype(bool).sum() == 3  # the axis pair shares one pixel, nothing else is drawn


def test_render_textured_shows_the_texture_colour():
    from atlasnet_lib.templates import square_grid

    UV, F = square_grid(3)
    UV = UV.astype(np.float64)
    V = np.c_[UV[:, 0], UV[:, 1] * 0.6, 0.3 * UV[:, 1]]
    red = Image.new("RGB", (8, 8), (255, 0, 0))
    img = viz.render_textured(V, F, UV, red, azimuth=0, elevation=25, size=32, supersample=1)
    hit = img[..., 3] == 255
    assert hit.any()
    assert (img[hit][:, 1] == 0).all() and (img[hit][:, 0] > 0).all()


def test_renderers_reject_colours_they_cannot_read():
    V, F, C = _arms()
    with pytest.raises(ValueError, match="float colours must lie in \\[0, 1\\]"):
        viz.render_mesh(V, F, C * 255)
    with pytest.raises(ValueError, match="vertex_colors must be"):
        viz.render_mesh(V, F, C[:5])
    with pytest.raises(ValueError, match="not both"):
        viz.render_mesh(V, F, C, face_colors=np.ones((len(F), 3)))
    with pytest.raises(ValueError, match="UV has"):
        viz.render_textured(V, F, np.zeros((3, 2)), Image.new("RGB", (2, 2)))


def test_image_grid_puts_images_row_major_with_titles_and_leaves_the_rest_empty():
    import matplotlib.pyplot as plt

    images = [np.full((4, 5, 3), k, np.uint8) for k in range(7)]
    fig = viz.image_grid(images, [f"image {k}" for k in range(7)], ncols=3, row_labels=["a", "b", "c"])
    axes = fig.axes
    assert len(axes) == 9
    for k, ax in enumerate(axes):
        shown = ax.get_images()
        if k < 7:
            assert np.array_equal(shown[0].get_array(), images[k]) and ax.get_title() == f"image {k}"
        else:
            assert not shown
    assert [axes[3 * r].get_ylabel() for r in range(3)] == ["a", "b", "c"]
    positions = np.array([ax.get_position().bounds[:2] for ax in axes[:6]])
    assert positions[1, 0] > positions[0, 0] and positions[3, 1] < positions[0, 1]  # right, then down
    plt.close(fig)
    with pytest.raises(ValueError, match="2 titles for 7 images"):
        viz.image_grid(images, ["a", "b"])


def test_mosaic_tiles_row_major_with_gaps():
    images = np.arange(5, dtype=float)[:, None, None, None] * np.ones((5, 2, 3, 1)) + 10
    out = viz.mosaic(images, gap=1, fill=-1.0)
    assert out.shape == (2 * 2 + 1, 3 * 3 + 2, 1)  # ceil(sqrt(5)) = 3 columns, 2 rows
    assert (out[0:2, 0:3] == 10).all() and (out[0:2, 4:7] == 11).all() and (out[0:2, 8:11] == 12).all()
    assert (out[3:5, 0:3] == 13).all() and (out[3:5, 4:7] == 14).all()
    assert (out[2] == -1).all() and (out[:, 3] == -1).all() and (out[3:5, 8:11] == -1).all()
    assert viz.mosaic(images, ncols=5, gap=0).shape == (2, 15, 1)


def test_crop_keeps_the_content_and_a_margin():
    image = np.zeros((20, 30, 4), np.uint8)
    image[5:8, 10:20] = 255
    assert viz.crop(image, pad=2).shape == (3 + 4, 10 + 4, 4)
    white = np.full((20, 30, 3), 255, np.uint8)
    white[0:3, 25:30] = 0
    assert viz.crop(white, pad=2).shape == (5, 7, 3)
    assert viz.crop(np.zeros((4, 4, 4), np.uint8)).shape == (4, 4, 4)


def test_checker_colors_alternate_over_the_unit_square():
    uv = np.array([[0.05, 0.05], [0.2, 0.05], [0.2, 0.2], [0.99, 0.0]])
    rgb = viz.checker_colors(uv, squares=8, colors=((1, 2, 3), (9, 8, 7)))
    assert rgb.dtype == np.uint8
    assert rgb.tolist() == [[1, 2, 3], [9, 8, 7], [1, 2, 3], [9, 8, 7]]
    with pytest.raises(ValueError, match="uv must be \\[n, 2\\]"):
        viz.checker_colors(np.zeros((3, 3)))


def test_draw_uv_fills_each_uv_triangle_with_its_colour():
    import matplotlib.pyplot as plt

    uv = np.array([[0.1, 0.1], [0.9, 0.1], [0.1, 0.9], [0.9, 0.9]])
    F = np.array([[0, 1, 2], [1, 3, 2]])
    fig, ax = plt.subplots()
    try:
        collection = viz.draw_uv(ax, uv, F, np.array([[255, 0, 0], [0, 0, 255]], np.uint8), title="two")
        np.testing.assert_allclose(collection.get_facecolors()[:, :3], [[1, 0, 0], [0, 0, 1]])
        assert [np.asarray(p.vertices[:3]).tolist() for p in collection.get_paths()] == uv[F].tolist()
        assert ax.get_xlim() == (0.0, 1.0) and ax.get_ylim() == (0.0, 1.0) and ax.get_title() == "two"
        with pytest.raises(ValueError, match=r"face_colors must be \[2, 3\] or \[2, 4\]"):
            viz.draw_uv(ax, uv, F, np.zeros((4, 3)))
    finally:
        plt.close(fig)
