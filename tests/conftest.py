"""Shared fixtures for the data tests: the real caches are built once per session (or reused from disk)."""
import pytest


@pytest.fixture(scope="session")
def data_caches():
    """Build or reuse $ATLASNET_CACHE (default <repo>/cache): CC0 objects in AtlasNet layout + 2,300 anny bodies."""
    from atlasnet_lib.data import cache_root, ensure_caches

    report = ensure_caches()
    assert not report["objects"]["skipped"], report["objects"]["skipped"]
    return cache_root()


# The deliberately broken notebooks are inputs of tests/test_browser.py (a test of the test), not notebooks to run
# with nbmake.
collect_ignore_glob = ["browser/*.ipynb"]
