"""atlasnet_lib.viewer on the kernel side: shapes, controls, the echo, in-place updates, static pictures; and the
rule that every interactive view in a saved notebook comes with a static PNG. The browser side is
tests/test_browser.py."""

import io
import json
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("k3d")

from atlasnet_lib import viewer  # noqa: E402
from atlasnet_lib.config import preset  # noqa: E402
from atlasnet_lib.meshing import grid_mesh  # noqa: E402
from atlasnet_lib.models import AtlasNet, PatchDecoder  # noqa: E402
from atlasnet_lib.viz import AZIMUTH, ELEVATION, view_direction  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"


@pytest.fixture(scope="module")
def decoder():
    torch.manual_seed(0)
    mlp = PatchDecoder(n_patches=4, template_dim=2, latent_dim=8, widths=(32, 32), batch_norm=False).eval()
    return lambda z, s: mlp(s, z)


def _image(png: bytes):
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def test_shape_checks_faces_and_colours():
    V = np.random.default_rng(0).random((10, 3))
    with pytest.raises(ValueError, match="indexes vertex 10"):
        viewer.Shape(V, [[0, 1, 10]])
    with pytest.raises(ValueError, match="for 10 vertices"):
        viewer.Shape(V, colors=np.zeros((9, 3)))
    assert viewer.Shape(V).rgb.shape == (10, 3)
    assert (viewer.Shape(V, colors=np.ones((10, 3))).rgb == 255).all()  # floats in [0, 1]
    assert (viewer.Shape(V, colors=np.full((10, 4), 7, np.uint8)).rgb == 7).all()  # RGBA uint8
    scalars = viewer.Shape(V, colors=np.arange(10.0)).rgb  # viridis ends
    assert tuple(scalars[0]) != tuple(scalars[-1])
    assert viewer.packed(np.array([[255, 0, 1]], np.uint8))[0] == 0xFF0001


def test_resolution_explorer_echoes_after_updating_the_mesh(decoder):
    z = torch.randn(1, 8)
    ex = viewer.resolution_explorer(lambda s: decoder(z, s), "square", 4, values=(100, 400, 1600), start=400)
    mesh = ex.viewer.objects[0]
    assert ex.echo.value.startswith("vertices = 400: 400 vertices")
    assert len(mesh.vertices) == 400 and ex.updates == 0
    ex.control.value = 1600
    assert ex.echo.value.startswith("vertices = 1,600: 1,600 vertices"), ex.echo.value
    assert ex.updates == 1 and len(mesh.vertices) == 1600 and mesh.indices.max() < 1600
    V, F, _ = grid_mesh(lambda s: decoder(z, s), "square", 4, 1600)
    np.testing.assert_allclose(mesh.vertices, V, atol=1e-6)
    ex.control.value = 100  # shrinking: the indices never point past the vertices
    assert len(mesh.vertices) == 100 and mesh.indices.max() < 100
    for cls in ("atlas-viewer",):
        assert cls in ex.widget._dom_classes
    assert "atlas-control" in ex.control._dom_classes and "atlas-echo" in ex.echo._dom_classes


def test_interpolation_explorer_ends_at_both_codes():
    torch.manual_seed(0)
    model = AtlasNet(preset("laptop", n_patches=4, latent_dim=8, decoder_widths=(8, 32))).eval()
    za, zb = torch.randn(1, 8), torch.randn(1, 8)
    ex = viewer.interpolation_explorer(model, za, zb, n_points=400, names=("a", "b"), steps=4)
    Va, Vb = model.generate_mesh(za, 400).vertices, model.generate_mesh(zb, 400).vertices
    np.testing.assert_allclose(ex.viewer.objects[0].vertices, Va, atol=1e-6)
    ex.control.value = 1.0
    np.testing.assert_allclose(ex.viewer.objects[0].vertices, Vb, atol=1e-6)
    assert ex.echo.value.startswith("t = 1.00: 0% a + 100% b"), ex.echo.value


def test_correspondence_explorer_greys_all_but_one_patch(decoder):
    shapes = {}
    for name in ("p", "q"):
        z = torch.randn(1, 8)
        shapes[name] = grid_mesh(lambda s: decoder(z, s), "square", 4, 400)
    ex = viewer.correspondence_explorer(shapes)
    ids = shapes["p"][2]
    colours = [viewer.packed(s.rgb) for s in ex.viewer.shapes]
    np.testing.assert_array_equal(colours[0], colours[1])  # one colour per template point, on both shapes
    ex.control.value = "2"
    assert ex.echo.value.startswith("patch = 2: patch 2 of 4 (100 vertices) on 2 shapes"), ex.echo.value
    grey = viewer.packed(viewer.GREY[None])[0]
    for obj in ex.viewer.objects:
        assert (obj.colors[ids != 1] == grey).all() and (obj.colors[ids == 1] != grey).any()
    other = dict(shapes, r=grid_mesh(lambda s: decoder(torch.randn(1, 8), s), "square", 4, 1600))
    with pytest.raises(ValueError, match="same template grid"):
        viewer.correspondence_explorer(other)


def test_toggle_explorer_switches_uvs_and_draws_both_states():
    from atlasnet_lib.parameterization import checker_texture
    from atlasnet_lib.templates import square_grid

    uv, F = square_grid(12)
    V = np.c_[uv, np.zeros(len(uv))]
    states = {"before": viewer.Shape(V, F, uvs=uv), "after": viewer.Shape(V, F, uvs=uv * 2)}
    ex = viewer.toggle_explorer(
        states, texture=checker_texture(64, 4), texture_squares=4, notes={"after": "twice as many squares"}
    )
    mesh = ex.viewer.objects[0]
    assert mesh.texture is not None and len(mesh.texture) > 0
    ex.control.value = "after"
    np.testing.assert_allclose(mesh.uvs, uv * 2)
    assert ex.echo.value == "view = after: twice as many squares"
    img = _image(ex.png())
    assert img.shape[1] > img.shape[0]  # both states, side by side
    with pytest.raises(ValueError, match="two states"):
        viewer.toggle_explorer({"only": states["before"]})


def test_a_failing_callback_is_shown_in_the_echo():
    import ipywidgets as widgets

    V = np.random.default_rng(0).random((20, 3))

    def compute(n):
        if n > 1:
            raise RuntimeError("boom")
        return viewer.Shape(V), "fine"

    ex = viewer.Explorer(widgets.IntSlider(value=1, min=1, max=3, description="n"), compute)
    assert ex.echo.value == "n = 1: fine"
    with pytest.raises(RuntimeError):
        ex.control.value = 2
    assert ex.echo.value == "error: RuntimeError: boom" and "atlas-error" in ex.echo._dom_classes


def test_point_clouds_and_static_pictures(decoder):
    V = np.random.default_rng(0).normal(size=(500, 3))
    view = viewer.AtlasViewer(viewer.Shape(V, colors=V[:, 1]))
    assert view.objects[0].positions.shape == (500, 3)
    png = view.png("a cloud")
    img = _image(png)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and (img.min(-1) < 200).mean() > 0.01
    z = torch.randn(1, 8)
    ex = viewer.resolution_explorer(lambda s: decoder(z, s), "square", 4, values=(100, 400, 1600), start=400)
    assert ex.static_values == [100, 400, 1600]
    row = _image(ex.png())
    assert row.shape[1] > 1.5 * row.shape[0]
    # the camera looks at the scene from the static picture's direction
    eye, target = np.array(ex.viewer.plot.camera[:3]), np.array(ex.viewer.plot.camera[3:6])
    direction = (eye - target) / np.linalg.norm(eye - target)
    np.testing.assert_allclose(direction, view_direction(AZIMUTH, ELEVATION), atol=1e-6)


def _widget_notebooks():
    for path in sorted((REPO / "notebooks").glob("*.ipynb")):
        nb = json.loads(path.read_text())
        if any(WIDGET_VIEW in o.get("data", {}) for c in nb["cells"] for o in c.get("outputs", [])):
            yield path, nb


@pytest.mark.checkout
def test_saved_notebooks_pair_every_interactive_view_with_a_png_and_carry_no_widget_state():
    """Every cell that shows an atlas viewer also shows its static PNG, and no widget state is saved."""
    found = list(_widget_notebooks())
    assert any(p.name == "07_explore.ipynb" for p, _ in found)
    for path, nb in found:
        assert "widgets" not in nb["metadata"], f"{path.name}: widget state saved (nbstripout strips it)"
        for i, cell in enumerate(nb["cells"]):
            if "viewer" not in "".join(cell["source"]):
                continue  # e.g. tqdm's progress bars are widgets too
            outputs = cell.get("outputs", [])
            views = [o for o in outputs if WIDGET_VIEW in o.get("data", {})]
            pngs = [o for o in outputs if "image/png" in o.get("data", {})]
            assert len(pngs) >= len(views), f"{path.name} cell {i}: an interactive view without its static PNG"
        assert path.stat().st_size < 3_000_000, f"{path.name}: {path.stat().st_size / 1e6:.1f} MB"


def test_a_saved_widget_reads_as_a_one_line_hint_not_its_repr(monkeypatch):
    import IPython.display
    import ipywidgets as widgets

    from atlasnet_lib import viewer

    shown = []
    monkeypatch.setattr(IPython.display, "display", lambda obj, raw=False: shown.append((obj, raw)))
    viewer.display_widget(widgets.VBox([widgets.IntSlider()]), "explorer")
    ((bundle, raw),) = shown
    assert raw and "application/vnd.jupyter.widget-view+json" in bundle
    assert bundle["text/plain"].startswith("(interactive explorer: run this cell in JupyterLab")
    assert "VBox" not in bundle["text/plain"]
