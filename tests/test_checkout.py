"""The library without a clone around it: folders from arguments or environment variables, and only
atlasnet_lib.checkout knowing the repository (its defaults for a clone)."""

import os
import re
from pathlib import Path

import pytest

import atlasnet_lib
from atlasnet_lib.data.paths import cache_root, data_root

PACKAGE = Path(atlasnet_lib.__file__).parent


def test_data_and_cache_roots_name_the_variable_to_set_when_nothing_is_given(monkeypatch):
    import atlasnet_lib.checkout as checkout

    monkeypatch.delenv("ATLASNET_DATA", raising=False)
    monkeypatch.delenv("ATLASNET_CACHE", raising=False)
    monkeypatch.setattr(checkout, "in_checkout", lambda: False)  # as from an installed wheel
    with pytest.raises(FileNotFoundError, match=r"set \$ATLASNET_DATA .*atlasnet_lib.data.fetch"):
        data_root()
    with pytest.raises(FileNotFoundError, match=r"set \$ATLASNET_CACHE"):
        cache_root()


def test_data_and_cache_roots_take_the_argument_before_the_variable(monkeypatch, tmp_path):
    (tmp_path / "objects").mkdir()
    (tmp_path / "objects" / "manifest.csv").write_text("file\n")
    monkeypatch.setenv("ATLASNET_DATA", str(tmp_path / "nowhere"))
    monkeypatch.setenv("ATLASNET_CACHE", str(tmp_path / "cache from env"))
    assert data_root(tmp_path / "objects") == tmp_path / "objects"
    with pytest.raises(FileNotFoundError, match=r"nowhere \(\$ATLASNET_DATA\): manifest.csv is missing"):
        data_root()
    assert cache_root() == tmp_path / "cache from env" and cache_root().is_dir()
    assert cache_root(tmp_path / "mine") == tmp_path / "mine"


def test_only_the_checkout_module_locates_the_repository():
    # A module that finds folders from its own file's location works only inside the clone; the rest may only
    # find its package data beside it (Path(__file__).with_name(...)).
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.relative_to(PACKAGE) == Path("checkout.py"):
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if "__file__" in line and not re.search(r"Path\(__file__\)\.with_name\(", line):
                offenders.append(f"{path.relative_to(PACKAGE)}:{n}: {line.strip()}")
    assert not offenders, "\n".join(offenders)


@pytest.mark.checkout
def test_a_clone_reads_its_own_folders_when_nothing_is_given_and_changes_no_variable(monkeypatch):
    import subprocess
    import sys

    from atlasnet_lib.checkout import CACHE_DIR, SHARED_OBJECTS

    monkeypatch.delenv("ATLASNET_DATA", raising=False)
    monkeypatch.delenv("ATLASNET_CACHE", raising=False)
    assert cache_root() == CACHE_DIR
    if (SHARED_OBJECTS / "manifest.csv").is_file():
        assert data_root() == SHARED_OBJECTS
    # importing the notebooks' tooling (or anything else) sets no environment variable
    code = (
        "import os, atlasnet_lib, atlasnet_lib.paper.notebook, atlasnet_lib.cli; "
        "print(sorted(k for k in os.environ if k.startswith('ATLASNET_')))"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("ATLASNET_")}
    assert (
        subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout.strip()
        == "[]"
    )


def test_reproduce_command_outside_a_clone_asks_for_the_checkpoints_folder(monkeypatch, capsys, tmp_path):
    import atlasnet_lib.checkout as checkout
    from atlasnet_lib.paper.cli import main

    monkeypatch.setattr(checkout, "in_checkout", lambda: False)
    assert main(["reproduce", "--quick"]) == 2
    assert "give --checkpoints DIR" in capsys.readouterr().err
    assert main(["reproduce", "--quick", "--checkpoints", str(tmp_path)]) == 2
    assert f"missing checkpoints: {{'ae_points': '{tmp_path}/ae_points.pt'" in capsys.readouterr().err
