"""AtlasNet.generate_mesh: one shape's surface as the template's regular grid carried through the decoder."""

import numpy as np
import pytest
import torch

from atlasnet_lib.checks import InputError
from atlasnet_lib.config import preset
from atlasnet_lib.models import AtlasMesh, AtlasNet
from atlasnet_lib.templates import sphere_mesh


def _model(**overrides) -> AtlasNet:
    torch.manual_seed(0)
    return AtlasNet(preset("laptop", latent_dim=32, decoder_widths=(32, 16), **overrides)).eval()


@pytest.mark.parametrize("template, n_patches, d", [("square", 5, 2), ("sphere", 1, 3)])
def test_generate_mesh_is_the_decoded_template_grid(template, n_patches, d):
    model = _model(template=template, n_patches=n_patches)
    z = torch.randn(1, 32)
    mesh = model.generate_mesh(z, 1000)
    assert isinstance(mesh, AtlasMesh) and mesh.template == template
    n = len(mesh.vertices)
    assert n >= 1000 and mesh.vertices.shape == (n, 3) and mesh.vertices.dtype == np.float32
    assert mesh.faces.shape[1] == 3 and mesh.faces.dtype == np.int64 and 0 <= mesh.faces.min()
    assert mesh.faces.max() == n - 1
    assert mesh.uv.shape == (n, d) and mesh.uv.dtype == np.float32
    assert mesh.patch_ids.shape == (n,) and set(np.unique(mesh.patch_ids)) == set(range(n_patches))
    grid, faces = model.template_grid(1000)  # [K, P, d]: the samples the mesh must be made of
    np.testing.assert_array_equal(mesh.uv, grid.reshape(-1, d))
    np.testing.assert_array_equal(mesh.faces, faces)
    with torch.no_grad():
        decoded = model.decode(z, torch.from_numpy(grid)[None]).reshape(-1, 3).numpy()
    np.testing.assert_allclose(mesh.vertices, decoded, atol=1e-6)
    # a network that runs in bf16 still meshes in float32, like evaluate's points
    model.precision = "bf16"
    np.testing.assert_array_equal(model.generate_mesh(z, 1000).vertices, mesh.vertices)


def test_generate_mesh_on_a_mesh_template_keeps_its_triangles():
    V, F = sphere_mesh(n_vertices=200)
    V = V * np.array([1.0, 0.5, 0.3], np.float32)
    torch.manual_seed(0)
    model = AtlasNet(
        preset("laptop", template="mesh", template_mesh="custom", n_patches=1, latent_dim=32, decoder_widths=(32, 16)),
        template_mesh=(V, F),
    ).eval()
    z = torch.randn(32)
    mesh = model.generate_mesh(z, 100)  # a mesh template is decoded at its own vertices, whatever n_points
    np.testing.assert_allclose(mesh.uv, V, atol=1e-6)
    np.testing.assert_array_equal(mesh.faces, F)
    with torch.no_grad():
        decoded = model.decode(z[None], torch.from_numpy(V)[None, None])[0, 0].numpy()
    np.testing.assert_allclose(mesh.vertices, decoded, atol=1e-6)


def test_generate_mesh_is_the_same_in_any_chunking_and_for_l_or_1_by_l():
    model = _model(n_patches=4)
    z = torch.randn(32)
    whole = model.generate_mesh(z, 900, chunk=10**9)
    pieces = model.generate_mesh(z[None], 900, chunk=7)
    np.testing.assert_allclose(pieces.vertices, whole.vertices, atol=1e-6)
    np.testing.assert_array_equal(pieces.faces, whole.faces)


def test_generate_mesh_meshes_one_shape_and_says_so():
    model = _model(n_patches=4)
    with pytest.raises(InputError, match=r"meshes one shape.*\(2, 32\).*once per shape"):
        model.generate_mesh(torch.randn(2, 32), 100)
    with pytest.raises(InputError, match="latent_dim=32"):
        model.generate_mesh(torch.randn(16), 100)
    with pytest.raises(InputError, match="NaN or Inf"):
        model.generate_mesh(torch.full((32,), float("nan")), 100)
    model.train()
    with pytest.raises(InputError, match="training mode"):
        model.generate_mesh(torch.randn(32), 100)


def test_encode_takes_one_input_or_a_batch_without_gradients():
    model = _model(n_patches=4)
    clouds = torch.rand(3, 300, 3, dtype=torch.float64)
    batch = model.encode(clouds)
    assert batch.shape == (3, 32) and batch.dtype == torch.float32 and not batch.requires_grad
    with torch.no_grad():
        torch.testing.assert_close(batch, model.encoder(clouds.float()))
    torch.testing.assert_close(model.encode(clouds[1]), batch[1:2])  # [N, 3]: one shape, [1, L]
    model.train()
    with pytest.raises(ValueError, match="training mode"):
        model.encode(clouds)
