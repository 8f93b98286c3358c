"""Warped renders for single view: each warped training shape comes with a render of that same warped shape."""

import numpy as np
import pytest

from atlasnet_lib.config import preset
from atlasnet_lib.data import ShapeDataset, ShapeNetDataset, formats
from atlasnet_lib.data.warped_renders import (
    VariantRenders,
    mix_plan,
    mix_points,
    mixed_dir,
    read_mix_plans,
    variants_dir,
    warp_variant,
)
from atlasnet_lib.viz.camera import DISTANCE, FOV_DEGREES, camera_frame


def tables_and_benches(**kw):
    return ShapeNetDataset(split="train", categories=["table", "bench"], **kw)


@pytest.fixture(scope="module")
def warped(data_caches, tmp_path_factory):
    cache = tmp_path_factory.mktemp("warped")
    return VariantRenders(tables_and_benches(), warped_renders=2, cache=cache), cache


def pixels_of(points, azimuth, elevation, size):
    """Where the renders' camera puts ``points`` (already in the unit ball): (row, col) integer pixels."""
    eye, forward, right, up = camera_frame(azimuth, elevation, DISTANCE)
    d = points - eye
    depth = d @ forward
    half = np.tan(np.deg2rad(FOV_DEGREES) / 2)
    x, y = (d @ right) / depth / half, (d @ up) / depth / half
    return (((1 - y) / 2 * size).astype(int).clip(0, size - 1), ((x + 1) / 2 * size).astype(int).clip(0, size - 1))


def test_every_training_shape_gets_its_variants_rendered_once(warped):
    ds, cache = warped[0].dataset, warped[1]
    for r in ds.records:
        assert formats.count_renders(variants_dir(cache, ds.seed, r.image_dir)) == 2, r.name
    stamp = [(variants_dir(cache, ds.seed, r.image_dir) / "00.png").stat().st_mtime_ns for r in ds.records]
    again = VariantRenders(tables_and_benches(), warped_renders=2, cache=cache)
    assert [(variants_dir(cache, 0, r.image_dir) / "00.png").stat().st_mtime_ns for r in again.dataset.records] == stamp


def test_a_variant_render_shows_the_warped_points_not_the_original_shape(warped):
    ds, cache = warped[0].dataset, warped[1]
    plain = tables_and_benches()
    gains = []
    for i, r in enumerate(ds.records):
        d = variants_dir(cache, ds.seed, r.image_dir)
        views = [list(map(float, line.split()[:2])) for line in (d / "rendering_metadata.txt").read_text().splitlines()]
        points = plain[i]["points"].numpy().astype(np.float64)
        for k, (az, el) in enumerate(views):
            mask = formats.read_render(d, k)[..., 3] > 0
            mask = mask | np.roll(mask, 1, 0) | np.roll(mask, -1, 0) | np.roll(mask, 1, 1) | np.roll(mask, -1, 1)
            warped_points, _ = warp_variant(points, None, ds.seed, r.name, k)
            inside = {}
            for label, P in (("warped", warped_points), ("plain", points)):
                c = (P.max(0) + P.min(0)) / 2  # the render's framing (unit_ball of the mesh), up to the scan
                rows, cols = pixels_of((P - c) / np.linalg.norm(P - c, axis=1).max(), az, el, mask.shape[0])
                inside[label] = mask[rows, cols].mean()
            assert inside["warped"] > 0.95, (r.name, k, inside)
            gains.append(inside["warped"] - inside["plain"])
    assert np.mean(gains) > 0.03  # the unwarped shape fits the variant's picture worse


def test_half_the_items_are_variants_whose_points_are_warped_and_seeded(warped):
    ds, _ = warped
    plain = tables_and_benches()
    ds.set_epoch(3), plain.set_epoch(3)
    varied = 0
    for i in range(len(ds)):
        a, b = ds[i], plain[i]
        if not np.array_equal(a["points"].numpy(), b["points"].numpy()):
            varied += 1
            assert not np.array_equal(a["image"].numpy(), b["image"].numpy())
            k = [
                j
                for j in range(2)
                if np.allclose(
                    warp_variant(b["points"].numpy().astype(np.float64), None, plain.seed, plain.records[i].name, j)[0],
                    a["points"].numpy(),
                    atol=1e-6,
                )
            ]
            assert len(k) == 1, plain.records[i].name
        assert np.array_equal(ds[i]["points"].numpy(), a["points"].numpy())  # the same item twice
    assert 0.2 < varied / len(ds) < 0.8


def test_warped_renders_are_refused_where_they_cannot_hold(data_caches, tmp_path):
    with pytest.raises(ValueError, match="resnet18"):
        preset("laptop", warped_renders=4)
    tables = ShapeNetDataset(split="train", categories=["table"])
    with pytest.raises(ValueError, match="random_flips"):
        VariantRenders(ShapeNetDataset(split="train", categories=["table"], random_flips=True), 2, cache=tmp_path)
    with pytest.raises(ValueError, match=">= 0"):
        preset("laptop", encoder="resnet18", warped_renders=-1)
    with pytest.raises(ValueError, match="resnet18"):
        preset("laptop", mixed_renders=4)
    with pytest.raises(ValueError, match="shape_mixing"):
        VariantRenders(ShapeNetDataset(split="train", categories=["table"], shape_mixing=0.5), 0, 2, cache=tmp_path)
    with pytest.raises(ValueError, match="with_images"):
        VariantRenders(ShapeNetDataset(split="train", categories=["table"], with_images=False), 0, 2, cache=tmp_path)
    with pytest.raises(ValueError, match=">= 0"):
        VariantRenders(tables, -1, 2, cache=tmp_path)
    with pytest.raises(ValueError, match="no variants"):
        VariantRenders(tables, 0, 0, cache=tmp_path)
    assert not list(tmp_path.iterdir())  # refused before rendering anything


@pytest.fixture(scope="module")
def mixed(data_caches, tmp_path_factory):
    cache = tmp_path_factory.mktemp("mixed")
    return VariantRenders(tables_and_benches(), mixed_renders=2, cache=cache), cache


def test_a_mixed_render_shows_the_two_joined_halves(mixed):
    ds, cache = mixed[0].dataset, mixed[1]
    plain = tables_and_benches()
    by_name = {r.name: j for j, r in enumerate(ds.records)}
    rng = np.random.default_rng(0)
    for i, r in enumerate(ds.records):
        d = mixed_dir(cache, ds.seed, r.image_dir)
        if not (d / "mix.json").is_file():  # alone in its category: nothing to join it to
            assert [q.category for q in ds.records].count(r.category) == 1, r.name
            continue
        plans = read_mix_plans(cache, ds.seed, r.image_dir)
        assert formats.count_renders(d) == 2 and len(plans) == 2, r.name
        views = [list(map(float, line.split()[:2])) for line in (d / "rendering_metadata.txt").read_text().splitlines()]
        for k, ((az, el), plan) in enumerate(zip(views, plans)):
            assert plan["partner"] != r.name
            assert ds.records[by_name[plan["partner"]]].category == r.category
            mask = formats.read_render(d, k)[..., 3] > 0
            mask = mask | np.roll(mask, 1, 0) | np.roll(mask, -1, 0) | np.roll(mask, 1, 1) | np.roll(mask, -1, 1)
            a = plain[i]["points"].numpy().astype(np.float64)
            b = plain[by_name[plan["partner"]]]["points"].numpy().astype(np.float64)
            P, _ = mix_points((a, None), (b, None), plan, 2500, rng)
            P = P * plan["scale"] + np.asarray(plan["center"])  # the render frames the joined mesh itself
            c = (P.max(0) + P.min(0)) / 2
            rows, cols = pixels_of((P - c) / np.linalg.norm(P - c, axis=1).max(), az, el, mask.shape[0])
            assert mask[rows, cols].mean() > 0.9, (r.name, k)
            # the joined shape is normalised as the dataset normalises every shape (UnitBall: radius 1)
            assert abs(np.linalg.norm(P - np.asarray(plan["center"]), axis=1).max() / plan["scale"] - 1) < 0.05


def test_mixed_variants_are_items_half_of_the_time_and_seeded(mixed):
    ds, _ = mixed
    plain = tables_and_benches()
    ds.set_epoch(2), plain.set_epoch(2)
    varied = sum(not np.array_equal(ds[i]["points"].numpy(), plain[i]["points"].numpy()) for i in range(len(ds)))
    assert 0.2 < varied / len(ds) < 0.8
    assert all(np.array_equal(ds[i]["points"].numpy(), ds[i]["points"].numpy()) for i in range(len(ds)))
    again = VariantRenders(tables_and_benches(), mixed_renders=2, cache=mixed[1])
    again.set_epoch(2)
    assert all(np.array_equal(ds[i]["image"].numpy(), again[i]["image"].numpy()) for i in range(len(ds)))


def test_variant_share_sets_the_fraction_of_items_that_are_variants(warped):
    ds, cache = warped
    plain = tables_and_benches()

    def varied(share):
        d = VariantRenders(plain, warped_renders=2, variant_share=share, cache=cache)
        return sum(not np.array_equal(d[i]["points"].numpy(), plain[i]["points"].numpy()) for i in range(len(d)))

    assert varied(0.0) == 0 and varied(1.0) == len(ds)
    with pytest.raises(ValueError, match="variant_share"):
        VariantRenders(plain, warped_renders=2, variant_share=1.5, cache=cache)


def test_a_mix_plan_picks_its_partner_by_name_whatever_the_order_of_the_records(mixed):
    ds = mixed[0].dataset
    backwards = ShapeDataset(ds.records[::-1])
    n = len(ds)
    for i in range(n):
        assert sorted(ds.partners(i)) == ds.partners(i)  # record order
        assert all(ds.records[j].category == ds.records[i].category and j != i for j in ds.partners(i))
        assert mix_plan(backwards, n - 1 - i, 0) == mix_plan(ds, i, 0)


def test_an_item_without_its_render_is_the_item_less_its_image(data_caches):
    ds = tables_and_benches()
    ds.set_epoch(5)
    for i in range(3):
        whole, bare = ds[i], ds.item(i, render=False)
        assert "image" in whole and "image" not in bare and whole.keys() - bare.keys() == {"image"}
        assert all(np.array_equal(whole[k], bare[k]) for k in ("points", "normals"))
