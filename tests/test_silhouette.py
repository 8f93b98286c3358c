"""Single view refined to the input's silhouette: the camera model matches the renderer's, the render frame is the
one the renders use, bad images and views are refused clearly, and refinement fits the outline without touching
the network."""

import numpy as np
import pytest
import torch
import trimesh

from atlasnet_lib.checks import InputError
from atlasnet_lib.config import preset
from atlasnet_lib.data import formats
from atlasnet_lib.losses import chamfer_distance
from atlasnet_lib.models import build_model
from atlasnet_lib.refine import RefineConfig, image_code, refine_to_silhouette, render_frame, silhouette
from atlasnet_lib.viz import raycast
from atlasnet_lib.viz.camera import project


def _box_render(az=40.0, el=27.0, size=64):
    mesh = trimesh.creation.box(extents=[1.6, 0.7, 0.9])
    mesh.apply_translation([0.3, -0.2, 0.1])
    V = raycast.unit_ball(mesh.vertices)
    images, _ = raycast.render_views(mesh.vertices, mesh.faces, views=[(az, el)], size=size)
    return trimesh.Trimesh(V, mesh.faces), images[0]


def test_points_projected_through_the_render_camera_land_on_the_rendered_silhouette():
    mesh, rgba = _box_render()
    surface = torch.tensor(trimesh.sample.sample_surface(mesh, 4000, seed=0)[0], dtype=torch.float32)
    uv = project(surface, 40.0, 27.0)
    size = rgba.shape[0]
    cols = ((uv[:, 0] + 1) / 2 * size).long().clamp(0, size - 1)
    rows = ((1 - uv[:, 1]) / 2 * size).long().clamp(0, size - 1)
    inside = rgba[rows.numpy(), cols.numpy(), 3] > 0
    assert inside.mean() > 0.99
    # and they cover it: every silhouette pixel has a projected point within about a pixel
    d = chamfer_distance(torch.from_numpy(silhouette(rgba))[None], uv[None]).dist_xy.sqrt()
    assert d.max().item() < 2.5 * 2 / size


def test_render_frame_is_the_renders_unit_ball_and_ignores_the_networks_shift_and_scale():
    points = torch.rand(500, 3, dtype=torch.float64) * torch.tensor([2.0, 1.0, 0.5], dtype=torch.float64)
    framed = render_frame(points)
    assert np.allclose(framed.numpy(), raycast.unit_ball(points.numpy()))
    assert torch.allclose(render_frame(3.0 * points + torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)), framed)


@pytest.mark.parametrize(
    "image, message",
    [
        (np.zeros((8, 8, 3), np.uint8), "RGBA"),
        (np.zeros((8, 6, 4), np.uint8), "square"),
        (np.zeros((8, 8, 4), np.uint8), "marks no pixel"),
        (np.full((8, 8, 4), 255, np.uint8), "marks every pixel"),
    ],
)
def test_an_image_without_a_silhouette_is_refused_with_what_is_wrong(image, message):
    with pytest.raises(InputError, match=message):
        silhouette(image)


def _tiny_single_view():
    cfg = preset("laptop").replace(
        encoder="resnet18",
        image_size=32,
        resnet_width=4,
        n_patches=2,
        latent_dim=16,
        decoder_widths=(16, 16),
        precision="fp32",
    )
    torch.manual_seed(0)
    return build_model(cfg).eval()


def test_refinement_fits_the_silhouette_deterministically_and_leaves_the_network_unchanged():
    model = _tiny_single_view()
    _, rgba = _box_render(size=32)
    state = {k: v.clone() for k, v in model.state_dict().items()}
    config = RefineConfig(steps=30, lr=0.05, n_points=400)
    refined = refine_to_silhouette(model, rgba, (40.0, 27.0), config, progress=False)
    assert len(refined.losses) == 31 and refined.losses[-1] < 0.7 * refined.losses[0]
    assert refined.model is model and all(torch.equal(v, model.state_dict()[k]) for k, v in state.items())
    assert not torch.equal(refined.latent, image_code(model, rgba))
    again = refine_to_silhouette(model, rgba, (40.0, 27.0), config, progress=False)
    assert torch.equal(again.latent, refined.latent)
    # a rendering_metadata row gives the camera of (azimuth, elevation) with the renderer's defaults (its distance
    # is written to 6 decimals, so the fits agree closely, not bit for bit)
    row = [float(v) for v in raycast.metadata_lines([(40.0, 27.0)]).split()]
    from_row = refine_to_silhouette(model, rgba, row, config, progress=False)
    assert from_row.losses[0] == pytest.approx(refined.losses[0], rel=1e-4)
    assert from_row.losses[-1] == pytest.approx(refined.losses[-1], rel=0.05)


def test_refinement_to_a_silhouette_refuses_point_networks_decoder_refinement_and_bad_views():
    model = _tiny_single_view()
    _, rgba = _box_render(size=32)
    points_net = build_model(
        preset("laptop").replace(n_patches=2, latent_dim=16, decoder_widths=(16,), encoder_widths=(8, 16))
    )
    with pytest.raises(TypeError, match="single-view network"):
        refine_to_silhouette(points_net, rgba, (0, 25))
    with pytest.raises(ValueError, match="moves only the code"):
        refine_to_silhouette(model, rgba, (0, 25), RefineConfig(what="latent+decoder"))
    for view, message in [
        ((1.0, 2.0, 3.0), r"view \(1.0, 2.0, 3.0\): expected \(AZIMUTH, ELEVATION\)"),
        ((0, 25, 10, 4.8, 25), "in-plane rotation"),
        ((0, 25, 0, 0.75, 25), "does not frame the shape"),
    ]:  # a 3D-R2N2 metadata row
        with pytest.raises(InputError, match=message):
            refine_to_silhouette(model, rgba, view)


def test_a_renders_camera_row_is_read_or_its_problem_named(tmp_path):
    views = [(10, 25), (20, 30)]
    formats.write_renders(tmp_path, np.zeros((2, 4, 4, 4), np.uint8), views, raycast.metadata_lines(views))
    assert formats.read_render_view(tmp_path, 1)[:2] == (20.0, 30.0)
    with pytest.raises(InputError, match="no row 2"):
        formats.read_render_view(tmp_path, 2)
    (tmp_path / "rendering_metadata.txt").write_text("10 25 0 abc 25\n")
    with pytest.raises(InputError, match="not numbers"):
        formats.read_render_view(tmp_path, 0)
    with pytest.raises(InputError, match="no such file"):
        formats.read_render_view(tmp_path / "missing", 0)
