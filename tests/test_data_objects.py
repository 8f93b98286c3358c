"""The CC0 object cache: scanner points, renders, split, normalisation, canonical pose bookkeeping."""

import csv
import json

import numpy as np
import pytest
import torch
import trimesh

from atlasnet_lib.data import ShapeNetDataset, formats, list_objects, split_names
from atlasnet_lib.data.objects import canonical_mesh, read_orientation_table
from atlasnet_lib.data.paths import data_root


def test_every_object_has_30000_points_with_unit_normals(data_caches):
    entries = list_objects()
    assert len(entries) == 124
    for e in entries:
        data = np.load(formats.points_path(data_caches, e.synset, e.shape_id))
        assert data.shape == (30000, 6) and data.dtype == np.float32, e.file
        assert np.allclose(np.linalg.norm(data[:, 3:], axis=1), 1, atol=1e-4), e.file


def test_scanner_normals_point_outward_on_watertight_models(data_caches):
    rows = [r for r in csv.DictReader(open(data_root() / "manifest.csv")) if r["watertight"] == "true"]
    pose = read_orientation_table()
    for row in rows[::7]:  # a spread over categories and sources; containment queries are the slow part
        p = pose[row["file"]]
        mesh = canonical_mesh(data_root() / row["file"], float(p["yaw_degrees"]), float(p["scale"]))
        tm = trimesh.Trimesh(mesh.V, mesh.F, process=False)
        pts, nrm = formats.read_points(formats.points_path(data_caches, row["synset"], row["file"].split("/")[1][:-4]))
        pick = np.random.default_rng(0).choice(len(pts), 2000, replace=False)
        eps = 2e-3 * np.ptp(mesh.V, axis=0).max()
        outside = ~tm.contains(pts[pick] + eps * nrm[pick])
        inside = tm.contains(pts[pick] - eps * nrm[pick])
        assert outside.mean() > 0.95 and inside.mean() > 0.9, (row["file"], outside.mean(), inside.mean())


def test_scanner_keeps_only_the_visible_surface():
    # A box with a second box hidden inside it: a scanner must not see the inner one.
    from atlasnet_lib.data import virtual_scan

    outer, inner = trimesh.creation.box((2, 2, 2)), trimesh.creation.box((0.5, 0.5, 0.5))
    both = trimesh.util.concatenate([outer, inner])
    pts, _ = virtual_scan(both.vertices, both.faces, n_points=5000)
    assert np.abs(pts).max(axis=1).min() > 0.99


def test_renders_are_24_nonempty_centred_137px_rgba(data_caches):
    for e in list_objects():
        d = formats.rendering_dir(data_caches, e.synset, e.shape_id)
        assert formats.count_renders(d) == 24, e.file
        meta = (d / "rendering_metadata.txt").read_text().splitlines()
        assert len(meta) == 24 and all(len(row.split()) == 5 for row in meta)
        for k in (0, 13):
            im = formats.read_render(d, k)
            assert im.shape == (137, 137, 4)
            alpha = im[..., 3] > 0
            assert alpha.mean() > 0.01, (e.file, k)
            assert not alpha[0].any() and not alpha[-1].any() and not alpha[:, 0].any() and not alpha[:, -1].any()
            ys, xs = np.nonzero(alpha)
            # The bounding box of the silhouette is centred (the camera looks at the bounding-box centre).
            assert abs((ys.min() + ys.max()) / 2 - 68) < 20 and abs((xs.min() + xs.max()) / 2 - 68) < 20, e.file


def test_renders_use_model_colours(data_caches):
    e = next(e for e in list_objects() if e.shape_id == "kenney_sedan")  # a red car
    im = formats.read_render(formats.rendering_dir(data_caches, e.synset, e.shape_id), 0).astype(float)
    fg = im[im[..., 3] == 255][:, :3]
    assert (fg[:, 0] > fg[:, 2] + 40).mean() > 0.2


def test_split_is_deterministic_disjoint_and_per_category(data_caches):
    split = json.loads((data_caches / "split.json").read_text())
    train, test = set(split["train"]), set(split["test"])
    assert not train & test and len(train | test) == 124
    for e in list_objects():
        if sum(x.category == e.category for x in list_objects()) >= 2:
            assert any(k.startswith(e.synset) for k in test), e.category
    names = [f"s{i}" for i in range(17)]
    assert split_names(names) == split_names(list(reversed(names)))
    assert len(split_names(names)[0]) == round(0.8 * 17)


def test_dataset_items_follow_the_interface_and_are_seeded(data_caches):
    a = ShapeNetDataset(split="train", seed=3)
    b = ShapeNetDataset(split="train", seed=3)
    assert len(a) + len(ShapeNetDataset(split="test")) == 124
    x, y = a[5], b[5]
    assert x["points"].shape == (2500, 3) and x["normals"].shape == (2500, 3)
    assert x["image"].shape == (3, 137, 137) and 0 <= x["image"].min() and x["image"].max() <= 1
    assert isinstance(x["category"], str) and isinstance(x["name"], str)
    assert np.array_equal(x["points"], y["points"])
    a.set_epoch(1)
    assert not np.array_equal(a[5]["points"], y["points"])


@pytest.mark.parametrize("mode", ["UnitBall", "BoundingBox", "Identity"])
def test_normalisation_modes_match_the_official_definitions(data_caches, mode):
    ds = ShapeNetDataset(split="test", categories=["chair"], normalization=mode, n_points=30000)
    pts = ds[0]["points"].numpy()
    raw = formats.read_points(ds.records[0].cloud)[0]
    if mode == "UnitBall":
        assert np.allclose(pts.mean(0), 0, atol=1e-4) and np.isclose(np.linalg.norm(pts, axis=1).max(), 1, atol=1e-4)
    elif mode == "BoundingBox":
        assert np.allclose((pts.max(0) + pts.min(0)) / 2, 0, atol=1e-4) and np.isclose(np.abs(pts).max(), 1, atol=1e-4)
    else:
        assert np.allclose(np.sort(pts, 0), np.sort(raw, 0))


def test_ground_truth_mesh_lies_on_the_item_points(data_caches):
    ds = ShapeNetDataset(split="test")
    for i in (0, len(ds) - 1):
        V, F = ds.ground_truth_mesh(i)
        pts = ds[i]["points"].numpy()
        _, dist, _ = trimesh.proximity.closest_point(trimesh.Trimesh(V, F, process=False), pts[:300])
        assert dist.max() < 1e-3, ds.records[i].name


def test_augmentation_is_off_by_default_and_changes_points_when_on(data_caches):
    plain = ShapeNetDataset(split="test", categories=["car"])[0]
    aug = ShapeNetDataset(
        split="test", categories=["car"], anisotropic_scaling=True, axis_rotation=True, random_flips=True
    )[0]
    assert not np.allclose(plain["points"], aug["points"])
    assert np.allclose(np.linalg.norm(aug["normals"].numpy(), axis=1), 1, atol=1e-4)


def test_training_items_leave_out_what_the_network_does_not_read_with_the_same_points(data_caches):
    from atlasnet_lib.config import preset
    from atlasnet_lib.data import VariantRenders, open_dataset

    aug = dict(anisotropic_scaling=True, random_flips=True, random_warp=0.05, shape_mixing=0.5)
    full = ShapeNetDataset(split="train", categories=["chair", "car"], **aug)
    nets = {
        "pointnet": preset("laptop", **aug),
        "points+normals": preset("laptop", model="points", predict_normals=True, **aug),
        "resnet18": preset("laptop", encoder="resnet18"),
    }
    lean = {k: open_dataset("objects", "train", cfg, ["chair", "car"], augment=True) for k, cfg in nets.items()}
    for epoch in (0, 1):
        for ds in (full, *lean.values()):
            ds.set_epoch(epoch)
        for i in range(len(full)):
            item, ae, pn = full[i], lean["pointnet"][i], lean["points+normals"][i]
            assert {"normals", "image"} <= set(item) and not {"normals", "image"} & set(ae)
            assert "normals" in pn and "image" not in pn
            assert torch.equal(item["points"], ae["points"]) and torch.equal(item["points"], pn["points"])
            assert torch.equal(item["normals"], pn["normals"])
    assert {"image"} <= set(lean["resnet18"][0]) and "normals" not in lean["resnet18"][0]
    with pytest.raises(ValueError, match="with_images"):
        VariantRenders(ShapeNetDataset(split="train", categories=["car"], with_images=False), warped_renders=2)


def test_orientation_table_covers_every_file_with_a_reason():
    table = read_orientation_table()
    files = [r["file"] for r in csv.DictReader(open(data_root() / "manifest.csv"))]
    assert sorted(table) == sorted(files)
    for row in table.values():
        assert row["evidence"] and float(row["yaw_degrees"]) in (0, 90, -90, 180)
        assert float(row["scale"]) == (1.0 if "kenney_" in row["file"] else 0.01)


def test_canonical_pose_puts_long_axes_where_shapenet_has_them():
    # Front is -Z: cars, rifles and boats are longer along Z than X; sofas and tables are wider along X
    # (except L-shaped corner pieces and the round and square tables).
    for e in list_objects():
        m = canonical_mesh(data_root() / e.file, e.yaw_degrees, e.scale)
        x, _, z = np.ptp(m.V, axis=0)
        if e.category in ("car", "rifle", "vessel"):
            assert z > x, e.file
        if e.category in ("sofa", "table") and not any(w in e.shape_id for w in ("corner", "round", "2017-table")):
            assert x >= z * 0.99, (e.file, x, z)
