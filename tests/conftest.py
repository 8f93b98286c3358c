"""Shared fixtures for the data tests: the real caches are built once per session (or reused from disk); the
``checkout`` marker for the tests that need the project's clone around them, and the ``slow`` marker that
``pytest -m "not slow" tests`` leaves out for a quick loop. The tiny training configs and data are in helpers.py."""

from pathlib import Path

import pytest

from atlasnet_lib.checkout import in_checkout

# In a clone the library reads its data and cache folders unless $ATLASNET_DATA / $ATLASNET_CACHE say otherwise. A
# copy of these tests run against an installed wheel (scripts/check_wheel.sh) gets both from the environment instead.
CHECKOUT = in_checkout() and (Path(__file__).resolve().parents[1] / "notebooks").is_dir()


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "checkout: needs the project's clone around the tests and the installed "
        "package (notebooks, checkpoints/laptop, benchmarks or scripts)",
    )
    config.addinivalue_line(
        "markers",
        "slow: trains for more than a few seconds, runs a training in a subprocess, "
        "executes notebooks, drives the browser, checks the wheel or evaluates every "
        "checkpoint; -m 'not slow' leaves these out for a quick loop",
    )


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.suffix == ".ipynb":  # a notebook that nbmake executes (bash run.sh test)
            item.add_marker(pytest.mark.slow)
    if CHECKOUT:
        return
    skip = pytest.mark.skip(
        reason="needs the project's clone (notebooks, checkpoints/laptop, benchmarks or "
        "scripts): the library is installed outside it here"
    )
    for item in items:
        if "checkout" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def data_caches():
    """Build or reuse $ATLASNET_CACHE (in a clone: <repo>/cache): CC0 objects in AtlasNet layout + 2,300 anny bodies."""
    from atlasnet_lib.data import cache_root, ensure_caches

    report = ensure_caches()
    assert not report["objects"]["skipped"], report["objects"]["skipped"]
    return cache_root()


@pytest.fixture(scope="session")
def boxes_and_cans(tmp_path_factory):
    """A folder of 10 small meshes in two categories (MeshFolderDataset layout) for tiny CLI trainings."""
    import trimesh

    root = tmp_path_factory.mktemp("boxes_and_cans")
    for cat, make in {
        "boxes": lambda i: trimesh.creation.box(extents=[1 + 0.2 * i, 1, 0.5]),
        "cans": lambda i: trimesh.creation.cylinder(0.5, 1 + 0.3 * i),
    }.items():
        (root / cat).mkdir()
        for i in range(5):
            make(i).export(root / cat / f"{cat}{i}.obj")
    return root


# The deliberately broken notebooks are inputs of tests/test_browser.py (a test of the test), not notebooks to run
# with nbmake.
collect_ignore_glob = ["browser/*.ipynb"]
