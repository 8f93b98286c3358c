"""Template samples and regular grids: counts, ranges, orientation, no degenerate triangles."""

import numpy as np
import pytest
import torch

from atlasnet_lib.templates import (
    grid_shape_for,
    patch_grid,
    sphere_mesh,
    sphere_samples,
    square_grid,
    square_samples,
    template_grid,
    template_samples,
)


def _triangle_areas(V, F):
    V3 = np.pad(V, ((0, 0), (0, 3 - V.shape[1]))) if V.shape[1] < 3 else V
    return 0.5 * np.linalg.norm(np.cross(V3[F[:, 1]] - V3[F[:, 0]], V3[F[:, 2]] - V3[F[:, 0]]), axis=1)


def test_square_samples_are_uniform_in_unit_square_and_differ_per_shape():
    s = square_samples(4, 25, 100, torch.Generator().manual_seed(0))
    assert s.shape == (4, 25, 100, 2)
    assert s.min() >= 0 and s.max() <= 1
    assert not torch.equal(s[0], s[1])  # drawn per shape, not one draw for the whole batch
    big = square_samples(1, 1, 200_000, torch.Generator().manual_seed(1))
    assert abs(big.mean().item() - 0.5) < 0.005 and abs(big.var().item() - 1 / 12) < 0.002


def test_square_samples_are_reproducible_with_a_seed():
    a = square_samples(2, 3, 10, torch.Generator().manual_seed(7))
    b = square_samples(2, 3, 10, torch.Generator().manual_seed(7))
    assert torch.equal(a, b)


@pytest.mark.parametrize("rows, cols", [(2, 2), (10, 10), (3, 7), (70, 70), (123, 45)])
def test_square_grid_counts_range_and_triangles(rows, cols):
    V, F = square_grid(rows, cols)
    assert V.shape == (rows * cols, 2) and F.shape == (2 * (rows - 1) * (cols - 1), 3)
    assert V.min() == 0 and V.max() == 1
    areas = _triangle_areas(V, F)
    cell = 1.0 / ((rows - 1) * (cols - 1))
    assert np.allclose(areas, cell / 2)  # every triangle is half a grid cell: none degenerate
    assert np.isclose(areas.sum(), 1.0)
    # Counter-clockwise in the uv plane: positive signed area.
    e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    assert (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0).all()
    assert len(np.unique(np.sort(F, axis=1), axis=0)) == len(F)


def test_grid_shape_for_picks_the_paper_grid():
    assert grid_shape_for(100) == (10, 10)  # 2500 points over 25 patches
    assert grid_shape_for(4900) == (70, 70)  # 122,500 points over 25 patches
    r, c = grid_shape_for(101)
    assert r * c >= 101
    with pytest.raises(ValueError):
        grid_shape_for(3)


def test_patch_grid_offsets_faces_per_patch():
    V, F = patch_grid(5, 4, 6)
    assert V.shape == (5, 24, 2) and F.shape == (5 * 2 * 3 * 5, 3)
    per_patch = F.reshape(5, -1, 3) // 24
    assert (per_patch == np.arange(5)[:, None, None]).all()


def test_sphere_samples_lie_on_unit_sphere_and_are_uniform():
    s = sphere_samples(3, 50_000, torch.Generator().manual_seed(0))
    assert s.shape == (3, 1, 50_000, 3)
    assert torch.allclose(s.norm(dim=-1), torch.ones(()), atol=1e-6)
    assert s.mean(dim=(0, 1, 2)).abs().max() < 0.01
    assert not torch.equal(s[0], s[1])


@pytest.mark.parametrize("frequency", [1, 2, 3, 5, 16, 25])
def test_sphere_mesh_any_frequency_is_a_closed_regular_sphere(frequency):
    V, F = sphere_mesh(frequency=frequency)
    f = frequency
    assert V.shape == (10 * f * f + 2, 3) and F.shape == (20 * f * f, 3)
    assert np.allclose(np.linalg.norm(V, axis=1), 1, atol=1e-6)
    areas = _triangle_areas(V.astype(np.float64), F)
    assert areas.min() > 0.3 * areas.mean()  # geodesic grid: no sliver or degenerate triangle
    # Closed 2-manifold: every edge in exactly two faces; Euler characteristic 2.
    edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()
    assert len(V) - len(counts) + len(F) == 2
    # Outward orientation.
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    assert ((n * V[F].mean(1)).sum(1) > 0).all()


def test_sphere_mesh_by_vertex_count_is_not_limited_to_2562():
    assert len(sphere_mesh(n_vertices=2562)[0]) == 2562
    V, _ = sphere_mesh(n_vertices=10_000)
    assert 10_000 <= len(V) < 10_700
    with pytest.raises(ValueError):
        sphere_mesh(n_vertices=5)
    with pytest.raises(ValueError):
        sphere_mesh()


def test_template_dispatch_gives_training_and_grid_shapes():
    assert template_samples("square", 2, 25, 2500).shape == (2, 25, 100, 2)
    assert template_samples("sphere", 2, 1, 2500).shape == (2, 1, 2500, 3)
    V, F = template_grid("square", 25, 2500)
    assert V.shape == (25, 100, 2) and F.max() == 2499
    V, F = template_grid("sphere", 1, 2500)
    assert V.shape == (1, 2562, 3)
    with pytest.raises(ValueError, match="one patch"):
        template_samples("sphere", 2, 5, 2500)
    with pytest.raises(ValueError, match="unknown template"):
        template_grid("torus", 1, 100)


def test_mesh_template_samples_lie_on_the_template_surface_and_grid_subdivides():
    import trimesh

    from atlasnet_lib.templates import mesh_grid, mesh_samples

    box = trimesh.creation.box(extents=[2, 1, 0.5])
    V, F = torch.tensor(box.vertices, dtype=torch.float32), torch.tensor(box.faces)
    s = mesh_samples(V, F, 3, 4000, torch.Generator().manual_seed(0))
    assert s.shape == (3, 1, 4000, 3)
    half = torch.tensor([1.0, 0.5, 0.25])
    on_face = ((s.abs() - half).abs() < 1e-5).any(-1)
    assert on_face.all() and (s.abs() <= half + 1e-5).all()
    # Area-uniform: the two 2 x 1 faces hold 2*2/(2*(2+1+0.5)) = 4/7 of the area.
    frac = ((s[..., 2].abs() - 0.25).abs() < 1e-5).float().mean().item()
    assert abs(frac - 4 / 7) < 0.02
    G, GF = mesh_grid(box.vertices, box.faces, 100)
    assert G.shape[0] == 1 and G.shape[1] >= 100 and GF.max() == G.shape[1] - 1
    assert np.allclose(np.abs(G[0]).max(0), [1, 0.5, 0.25])


def test_atlasnet_with_mesh_template_carries_it_in_the_checkpoint(tmp_path):
    import trimesh

    from atlasnet_lib.api import load
    from atlasnet_lib.checkpoints import save_checkpoint
    from atlasnet_lib.config import preset
    from atlasnet_lib.models import build_model

    path = tmp_path / "ref.obj"
    trimesh.creation.capsule(1.0, 0.3).export(path)
    cfg = preset("laptop", template="mesh", template_mesh=str(path), n_patches=1, n_points=500)
    model = build_model(cfg).eval()
    assert torch.allclose(model.template_V.norm(dim=1).max(), torch.tensor(1.0))  # normalised to the unit ball
    x = torch.rand(2, 300, 3)
    save_checkpoint(tmp_path / "c.pt", {"model": model.state_dict(), "config": cfg.to_dict()})
    path.unlink()  # the checkpoint alone must suffice
    again = load(tmp_path / "c.pt")
    grid, _ = again.template_grid(500)
    samples = torch.from_numpy(grid).expand(2, -1, -1, -1)
    assert torch.equal(model(x, samples=samples), again(x, samples=samples))
