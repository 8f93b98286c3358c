"""The library without a clone around it: folders from arguments or environment variables, and only
atlasnet_lib.notebook knowing the repository (its defaults for a clone)."""

import os
import re
from pathlib import Path

import pytest

import atlasnet_lib
from atlasnet_lib.data.paths import cache_root, data_root

PACKAGE = Path(atlasnet_lib.__file__).parent


def test_data_and_cache_roots_name_the_variable_to_set_when_nothing_is_given(monkeypatch):
    monkeypatch.delenv("ATLASNET_DATA", raising=False)
    monkeypatch.delenv("ATLASNET_CACHE", raising=False)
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


def test_only_the_notebook_package_locates_the_repository():
    # A module that finds folders from its own file's location works only inside the clone; the core may only
    # find its package data beside it (Path(__file__).with_name(...)).
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.relative_to(PACKAGE).parts[0] == "notebook":
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if "__file__" in line and not re.search(r"Path\(__file__\)\.with_name\(", line):
                offenders.append(f"{path.relative_to(PACKAGE)}:{n}: {line.strip()}")
    assert not offenders, "\n".join(offenders)


@pytest.mark.checkout
def test_checkout_defaults_fill_only_the_variables_not_set(monkeypatch):
    from atlasnet_lib.notebook.repo import CACHE_DIR, use_checkout_defaults

    monkeypatch.setenv("ATLASNET_DATA", "/somewhere/objects")
    monkeypatch.delenv("ATLASNET_CACHE", raising=False)
    assert use_checkout_defaults() == {"ATLASNET_CACHE": str(CACHE_DIR)}
    assert os.environ["ATLASNET_DATA"] == "/somewhere/objects" and os.environ["ATLASNET_CACHE"] == str(CACHE_DIR)
    assert use_checkout_defaults() == {}


def test_reproduce_command_outside_a_clone_asks_for_the_checkpoints_folder(monkeypatch, capsys, tmp_path):
    import atlasnet_lib.notebook.repo as repo
    from atlasnet_lib.cli import main

    monkeypatch.setattr(repo, "in_checkout", lambda: False)
    assert main(["reproduce", "--quick"]) == 2
    assert "give --checkpoints DIR" in capsys.readouterr().err
    assert main(["reproduce", "--quick", "--checkpoints", str(tmp_path)]) == 2
    assert f"missing checkpoints: {{'ae_points': '{tmp_path}/ae_points.pt'" in capsys.readouterr().err
