"""The public API (``import atlasnet_lib as an``): every shipped network through the same calls, results in the
input's frame, and the guarantees of saving."""

import os
import shlex
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

import atlasnet_lib as an
from atlasnet_lib.checks import InputError
from atlasnet_lib.inputs import frame_rotation

REPO = Path(__file__).resolve().parents[1]
ROOT = Path(os.environ.get("ATLASNET_CHECKPOINTS") or REPO / "checkpoints" / "laptop")
pytestmark = pytest.mark.skipif(
    not (ROOT / "ae_25patches.pt").is_file(), reason=f"no shipped checkpoints at {ROOT} (set $ATLASNET_CHECKPOINTS)"
)
NAMES = sorted(p.stem for p in ROOT.glob("*.pt"))


@pytest.fixture(scope="module")
def objects(data_caches):
    from atlasnet_lib.data import ShapeNetDataset

    return ShapeNetDataset(split="test", n_points=2500, with_images=True)


@pytest.fixture(scope="module")
def bodies(data_caches):
    from atlasnet_lib.data import HumansDataset

    return HumansDataset(split="test", n_points=2500)


def _user_file(tmp_path, V, F, rotation=None, scale=1.0, shift=(0.0, 0.0, 0.0), name="shape.obj") -> Path:
    """A mesh written as a user's file: ``rotation`` takes the network's frame to the file's."""
    V = np.asarray(V, np.float64)
    V = (V if rotation is None else V @ np.asarray(rotation).T) * scale + np.asarray(shift)
    path = tmp_path / name
    trimesh.Trimesh(V, F, process=False).export(path)
    return path


def _mesh_chamfer(path_a, path_b, n=20_000) -> float:
    """Symmetric squared Chamfer between surface samples of two mesh files, in their units."""
    from scipy.spatial import cKDTree

    a, b = (trimesh.load(p, process=False, force="mesh").sample(n, seed=0) for p in (path_a, path_b))
    return float((cKDTree(b).query(a)[0] ** 2).mean() + (cKDTree(a).query(b)[0] ** 2).mean())


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.slow
def test_every_shipped_network_reconstructs_refines_and_evaluates_through_the_same_calls(
    name, objects, bodies, tmp_path
):
    model = an.pretrained(name, root=ROOT)
    assert not model.training and model.cfg is not None and model.record.training["command"]
    data = bodies if model.record.frame == "humans" else objects
    if model.reads_images:
        source = Path(data.records[0].image_dir) / "00.png"
    else:
        V, F = data.raw_mesh(0)
        source = _user_file(tmp_path, V, F, scale=100.0, shift=(5.0, -2.0, 1.0))
    refine = 0 if model.has_normals else 3
    result = an.reconstruct(model, source, refine=refine, n_points=2500, seed=0)
    assert np.isfinite(result.vertices).all() and len(result.vertices) >= 2500
    assert (result.faces is not None) == model.has_surface
    assert (result.patch_ids is None) == (not model.has_surface) == ("patch_ids" in result.report.get("missing", {}))
    if not model.reads_images:  # in the file's frame and units: the box of the output is the box of the input
        box = trimesh.load(source, force="mesh").bounds
        assert np.abs(result.vertices.min(0) - box[0]).max() < 0.2 * (box[1] - box[0]).max()
        assert result.report["chamfer_x1e3"] > 0
    if refine:
        assert result.report["refinement"]["steps"] == refine
    else:
        with pytest.raises(InputError, match="normals"):
            an.reconstruct(model, source, refine=2, n_points=2500)
    out = result.save(tmp_path / ("out.ply" if model.has_surface else "out.xyz"))
    assert out.is_file()
    # no data given: the data and categories the checkpoint records (leave-one-category-out networks recorded their
    # test Chamfer on the categories they were trained on)
    trained = shlex.split(model.record.training["command"])
    categories = trained[trained.index("--categories") + 1].split(",") if "--categories" in trained else None
    metrics = an.evaluate(model)
    assert (metrics["data"], metrics["categories"]) == (model.record.data, categories)
    assert metrics["chamfer_x1e3"] == pytest.approx(model.record.training["final_test_chamfer"] * 1e3, rel=1e-4)


def test_pretrained_lists_the_networks_it_knows_and_says_where_it_looked(tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match="available: .*ae_25patches"):
        an.pretrained("ae_26patches", root=ROOT)
    with pytest.raises(FileNotFoundError, match=f"{tmp_path / 'nowhere'}.*no such folder"):
        an.pretrained("ae_25patches", root=tmp_path / "nowhere")
    monkeypatch.setenv("ATLASNET_CHECKPOINTS", str(ROOT))
    assert an.pretrained("ae_sphere").cfg.template == "sphere"
    assert "ae_sphere" in an.available()


def test_load_reads_a_run_checkpoint_and_refuses_a_folder(tmp_path):
    model = an.load(ROOT / "ae_sphere.pt")
    assert model.kind.startswith("AtlasNet, a sphere") and model.record.frame == "objects"
    with pytest.raises(an.api.CheckpointError, match="is a folder"):
        an.load(tmp_path)


@pytest.mark.slow
def test_a_rotated_scaled_moved_file_comes_back_in_its_own_frame(objects, tmp_path):
    """The issue's five lines: a test shape turned Z-up and facing -Y, in centimetres, moved; ``up="auto"`` finds
    the frame and the saved mesh fits the file about as well as the same call on the upright shape."""
    pytest.importorskip("atlasnet_lib.orientation")
    model = an.pretrained("ae_25patches", root=ROOT)
    V, F = objects.raw_mesh(3)
    upright = _user_file(tmp_path, V, F, name="upright.obj")
    turned = frame_rotation("z", "-y").T  # file = R^T canonical for a file that is Z up and faces -Y
    moved = _user_file(tmp_path, V, F, turned, scale=100.0, shift=(30.0, -12.0, 7.0), name="x.obj")
    errors = {}
    for path, scale in ((upright, 1.0), (moved, 100.0)):
        r = an.reconstruct(model, path, refine=100, up="auto")
        out = r.save(tmp_path / f"{path.stem}_atlas.ply")
        errors[path.stem] = _mesh_chamfer(out, path) / scale**2
    assert r.report["frame"]["how"] == "auto"
    assert errors["x"] <= 1.1 * errors["upright"], errors


def test_points_baseline_has_no_faces_and_says_why(objects, tmp_path):
    model = an.pretrained("ae_points", root=ROOT)
    result = an.reconstruct(model, objects[0]["points"].numpy())
    assert result.faces is None and result.uv is None and result.patch_ids is None
    assert set(result.report["missing"]) == {"faces", "patch_ids", "uv"}
    with pytest.raises(InputError, match="point cloud"):
        an.texture(result)
    with pytest.raises(InputError, match="cannot write a point cloud"):
        result.save(tmp_path / "x.stl")
    with pytest.raises(InputError, match="needs normals"):
        an.reconstruct(model, objects[0]["points"].numpy(), method="psr")


def test_poisson_mesh_and_sphere_have_no_patches_so_texture_uses_xatlas(objects):
    sphere = an.pretrained("ae_sphere", root=ROOT)
    result = an.reconstruct(sphere, objects[0]["points"].numpy(), n_points=2500)
    assert result.uv.shape[1] == 3
    with pytest.raises(InputError, match="method='xatlas'"):
        an.texture(result, "slim")
    textured = an.texture(result, "xatlas")
    assert textured.uv.min() >= 0 and textured.uv.max() <= 1
    psr = an.reconstruct(
        an.pretrained("ae_25patches", root=ROOT), objects[0]["points"].numpy(), method="psr", n_points=2500
    )
    assert psr.patch_ids is None and "Poisson" in psr.report["missing"]["patch_ids"]


def test_saving_never_overwrites_the_input_the_checkpoint_or_an_existing_file(objects, tmp_path):
    model = an.pretrained("ae_5patches", root=ROOT)
    V, F = objects.raw_mesh(0)
    source = _user_file(tmp_path, V, F)
    result = an.reconstruct(model, source, n_points=2500)
    before = source.read_bytes()
    with pytest.raises(InputError, match="refusing to write over it"):
        result.save(source, overwrite=True)
    link = tmp_path / "link.obj"
    link.symlink_to(ROOT / "ae_5patches.pt")
    with pytest.raises(InputError, match="refusing to write over it"):
        result.save(link, overwrite=True)
    out = result.save(tmp_path / "out.ply")
    with pytest.raises(FileExistsError, match="already exists"):
        result.save(out)
    assert result.save(out, overwrite=True) == out and source.read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_the_same_seed_gives_the_same_reconstruction(objects):
    model = an.pretrained("ae_5patches", root=ROOT)
    points = objects[1]["points"].numpy()
    a, b = (an.reconstruct(model, points, refine=5, refine_decoder=True, seed=3, n_points=2500) for _ in range(2))
    assert np.array_equal(a.vertices, b.vertices)
    assert a.report["refinement"]["chamfer_x1e3_after"] < a.report["refinement"]["chamfer_x1e3_before"]


def test_single_view_refuses_auto_orientation_and_a_decoder_copy(objects):
    model = an.pretrained("svr_25patches", root=ROOT)
    image = Path(objects.records[0].image_dir) / "00.png"
    with pytest.raises(InputError, match="an image has none"):
        an.reconstruct(model, image, up="auto")
    with pytest.raises(InputError, match="moves only the code"):
        an.reconstruct(model, image, refine=5, refine_decoder=True)
    with pytest.raises(InputError, match="ELEVATION"):
        an.reconstruct(model, image, refine=5, view="north")
    result = an.reconstruct(model, image, refine=5, view=(30, 25), n_points=2500)
    assert result.report["refinement"]["camera_from"] == "view"


def test_bad_options_are_one_clear_error(objects):
    model = an.pretrained("ae_5patches", root=ROOT)
    points = objects[0]["points"].numpy()
    for kwargs, message in (
        ({"method": "marching"}, "method must be one of"),
        ({"refine": -1}, "refine is a number of steps"),
        ({"refine_decoder": True}, "goes with refine"),
        ({"view": (0, 0)}, "this network reads 3-D points"),
        ({"n_points": 0}, "n_points must be a positive"),
        ({"up": "q"}, "up: expected one of"),
        ({"up": "auto", "front": "z"}, "give front only with an explicit up"),
    ):
        with pytest.raises(InputError, match=message):
            an.reconstruct(model, points, **kwargs)
    with pytest.raises(TypeError, match="one of atlasnet_lib's networks"):
        an.reconstruct(torch.nn.Linear(3, 3), points)


def test_correspondence_carries_points_of_a_onto_b_in_b_s_frame(objects, tmp_path):
    model = an.pretrained("ae_25patches", root=ROOT)
    V, F = objects.raw_mesh(0)
    a = _user_file(tmp_path, V, F, name="a.obj")
    b = _user_file(tmp_path, V, F, scale=10.0, shift=(1.0, 2.0, 3.0), name="b.obj")
    corr = an.correspond(model, a, b)
    assert corr.points_a.shape == corr.points_b.shape == (len(V), 3) and corr.colors.shape == (len(V), 3)
    # the same shape scaled and moved: each point lands near its own copy
    expected = corr.points_a * 10.0 + np.array([1.0, 2.0, 3.0])
    extent = np.ptp(expected, axis=0).max()
    assert np.median(np.linalg.norm(corr.points_b - expected, axis=1)) < 0.05 * extent
    written = corr.save(tmp_path / "map")
    assert sorted(p.name for p in written.values()) == ["a.ply", "b.ply", "map.npz"]
    with pytest.raises(FileExistsError):
        corr.save(tmp_path / "map")
    with pytest.raises(InputError, match="not an image"):
        an.correspond(model, a, Path(objects.records[0].image_dir) / "00.png")
    with pytest.raises(InputError, match="no surface"):
        an.correspond(an.pretrained("ae_points", root=ROOT), a, b)


def test_show_stands_a_z_up_file_upright_and_describe_tabulates_the_records(objects, tmp_path):
    model = an.pretrained("ae_5patches", root=ROOT)
    V, F = objects.raw_mesh(0)
    turned = frame_rotation("z", "-y").T
    result = an.reconstruct(model, _user_file(tmp_path, V, F, turned), up="z", front="-y", n_points=2500)
    upright = result.upright()
    assert np.ptp(upright[:, 1]) == pytest.approx(np.ptp(result.vertices[:, 2]), rel=1e-5)  # its Z is the view's Y
    assert result.show()[:8] == b"\x89PNG\r\n\x1a\n"  # no kernel here: the static picture
    table = an.describe(model, an.pretrained("ae_points", root=ROOT)).splitlines()
    assert len(table) == 3 and table[1].startswith("ae_5patches") and "Points baseline" in table[2]
    assert f"{model.record.training['final_test_chamfer'] * 1e3:.2f}" in table[1]


def test_correspondence_colours_any_points_of_b(objects, tmp_path):
    model = an.pretrained("ae_5patches", root=ROOT)
    V, F = objects.raw_mesh(0)
    corr = an.correspond(model, (V, F), (V * 2.0, F), n_points=2500)
    colors = corr.colors_on(V * 2.0)
    assert colors.shape == (len(V), 3)
    assert np.abs(colors - corr.colors).mean() < 0.1  # the same shape, scaled: each vertex keeps about its colour
