"""Loaders for the real formats, on small fixture files the tests write: AtlasNet layout, FAUST, mesh folder."""

import json

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from atlasnet_lib.data import FaustDataset, MeshFolderDataset, ShapeNetDataset


@pytest.fixture
def data_atlasnet_layout(tmp_path):
    """Two chairs and three planes in AtlasNet's layout (planes without renders, chairs [N,3] without normals)."""
    rng = np.random.default_rng(0)
    for synset, n, cols in (("03001627", 2, 3), ("02691156", 3, 6)):
        for i in range(n):
            d = tmp_path / "ShapeNetV1PointCloud" / synset
            d.mkdir(parents=True, exist_ok=True)
            pts = rng.normal(size=(3000, 3)).astype(np.float32)
            data = pts if cols == 3 else np.concatenate([pts, pts / np.linalg.norm(pts, axis=1, keepdims=True)], 1)
            np.save(d / f"id{i}.points.ply.npy", data)
            if synset == "03001627":
                r = tmp_path / "ShapeNetV1Renderings" / synset / f"id{i}" / "rendering"
                r.mkdir(parents=True)
                for k in range(24):
                    im = np.zeros((137, 137, 4), np.uint8)
                    im[40:100, 40:100] = (255, 0, 0, 255)
                    Image.fromarray(im, "RGBA").save(r / f"{k:02d}.png")
    return tmp_path


def test_atlasnet_layout_loader_reads_points_images_and_official_split(data_atlasnet_layout):
    train = ShapeNetDataset(data_atlasnet_layout, split="train", n_points=500)
    test = ShapeNetDataset(data_atlasnet_layout, split="test", n_points=500)
    # Official rule without split.json: first int(0.8 n) sorted ids of each category train.
    assert sorted(r.name for r in train.records) == ["id0", "id0", "id1"]
    assert sorted((r.category, r.name) for r in test.records) == [("airplane", "id2"), ("chair", "id1")]
    chair = next(test[i] for i in range(len(test)) if test.records[i].category == "chair")
    assert chair["points"].shape == (500, 3) and "normals" not in chair
    assert chair["image"].shape == (3, 137, 137)
    assert torch.allclose(chair["image"][:, 0, 0], torch.ones(3))  # transparent -> white
    assert torch.allclose(chair["image"][:, 70, 70], torch.tensor([1.0, 0, 0]))
    plane = next(train[i] for i in range(len(train)) if train.records[i].category == "airplane")
    assert plane["normals"].shape == (500, 3) and "image" not in plane


def test_atlasnet_layout_loader_honours_split_json_and_categories(data_atlasnet_layout):
    (data_atlasnet_layout / "split.json").write_text(json.dumps({"train": ["02691156/id2"], "test": []}))
    ds = ShapeNetDataset(data_atlasnet_layout, split="train", categories=["airplane"])
    assert [r.name for r in ds.records] == ["id2"]


@pytest.fixture
def data_faust_layout(tmp_path):
    """A miniature FAUST: 100 registrations sharing one topology (a deformed sphere), 3 scans."""
    base = trimesh.creation.icosphere(subdivisions=2)
    reg = tmp_path / "training" / "registrations"
    scans = tmp_path / "training" / "scans"
    reg.mkdir(parents=True), scans.mkdir(parents=True)
    for i in range(100):
        V = base.vertices * [1 + 0.01 * i, 2, 1]
        trimesh.Trimesh(V, base.faces, process=False).export(reg / f"tr_reg_{i:03d}.ply")
    for i in (0, 1, 85):
        trimesh.creation.box((1, 2, 1)).export(scans / f"tr_scan_{i:03d}.ply")
    (reg / "notes.txt").write_text("not a registration")
    return tmp_path


def test_faust_loader_reads_registrations_with_correspondences_and_subject_split(data_faust_layout):
    train = FaustDataset(data_faust_layout, split="train", n_points=400)
    test = FaustDataset(data_faust_layout, split="test", n_points=400)
    assert len(train) == 80 and len(test) == 20 and test.records[0].name == "tr_reg_080"
    item = test[0]
    assert item["points"].shape == (400, 3) and item["normals"].shape == (400, 3)
    assert item["vertices"].shape == (162, 3) and item["faces"].shape == (320, 3)
    assert item["category"] == "human"


def test_faust_loader_reads_scans(data_faust_layout):
    ds = FaustDataset(data_faust_layout, split="train", subset="scans", n_points=100)
    assert [r.name for r in ds.records] == ["tr_scan_000", "tr_scan_001"] and "vertices" not in ds[0]


def test_mesh_folder_loader_reads_any_trimesh_format_with_folder_categories(tmp_path):
    for cat, maker in (("boxes", lambda: trimesh.creation.box()), ("balls", lambda: trimesh.creation.icosphere())):
        (tmp_path / cat).mkdir()
        for i, ext in enumerate(("obj", "ply", "stl", "off", "glb")):
            maker().export(tmp_path / cat / f"{cat}{i}.{ext}")
    train = MeshFolderDataset(tmp_path, split="train", n_points=300)
    test = MeshFolderDataset(tmp_path, split="test", n_points=300)
    assert len(train) == 8 and len(test) == 2 and train.categories == ["balls", "boxes"]
    item = test[0]
    assert item["points"].shape == (300, 3) and np.isclose(np.linalg.norm(item["points"], axis=1).max(), 1, atol=0.05)
    V, F = test.ground_truth_mesh(0)
    assert F.shape[1] == 3


def test_the_default_object_cache_is_built_on_first_use_and_reused(tmp_path, monkeypatch):
    import atlasnet_lib.data.objects as objects

    cache = tmp_path / "cache"
    monkeypatch.setenv("ATLASNET_CACHE", str(cache))
    calls = []

    def build():  # stands in for the 124-model scan: a two-chair cache in AtlasNet's layout, then its index
        calls.append(cache)
        d = cache / "ShapeNetV1PointCloud" / "03001627"
        d.mkdir(parents=True)
        for i in range(2):
            np.save(d / f"id{i}.points.ply.npy", np.random.default_rng(i).normal(size=(500, 3)).astype(np.float32))
        (cache / objects.INDEX_FILE).write_text("synset,shape_id\n")

    monkeypatch.setattr(objects, "preprocess_objects", build)
    ds = ShapeNetDataset(split="test", n_points=100)  # no cache yet: built first, not a missing-folder error
    assert calls == [cache] and len(ds) == 1
    ShapeNetDataset(split="train", n_points=100)
    assert len(calls) == 1  # there now: reused
