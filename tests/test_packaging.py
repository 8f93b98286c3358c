"""Packaging: the package declares ranges (so it installs beside a user's own torch), the set-up path pins the
tested versions, and environment.yml carries the same dependencies as pyproject.toml."""

import re
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.checkout

NAME = re.compile(r"^\s*-?\s*([A-Za-z0-9_.\-]+)")


def _name(requirement: str) -> str:
    return NAME.match(requirement).group(1).lower().replace("_", "-")


def _pyproject() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["project"]


def _pins(path: Path) -> dict[str, str]:
    lines = [line.split("#")[0].strip() for line in path.read_text().splitlines()]
    return dict(line.split("==") for line in lines if line)


def test_torch_is_a_range_in_the_package_and_an_exact_pin_in_the_constraints():
    torch_spec = [r for r in _pyproject()["dependencies"] if _name(r) == "torch"]
    assert torch_spec == ["torch>=2.13"]
    assert not [r for r in _pyproject()["dependencies"] if "==" in r]  # no exact pin forces a user's torch out
    # torch, and the linters whose rules the test command checks (they change between releases)
    assert _pins(REPO / "constraints.txt") == {"torch": "2.13.0", "ruff": "0.17.8", "import-linter": "2.18"}


def test_the_installed_torch_is_the_constrained_one():
    import torch

    assert torch.__version__.split("+")[0] == _pins(REPO / "constraints.txt")["torch"]


def test_run_sh_installs_everything_under_the_constraints_and_redoes_the_set_up_when_they_change():
    script = (REPO / "run.sh").read_text()
    installs = [line for line in script.splitlines() if re.match(r"\s*quiet_pip ", line)]
    assert installs[0].split()[-1] == "torch", "torch first, so nothing pulls a CUDA build"
    assert installs and all("-c constraints.txt" in line for line in installs)
    assert re.search(r"want=.*cat pyproject.toml constraints.txt run.sh", script)


def test_environment_yml_carries_every_dependency_of_pyproject_and_the_same_pins():
    project = _pyproject()
    wanted = {_name(r) for r in project["dependencies"]}
    for extra in ("notebooks", "test"):
        wanted |= {_name(r) for r in project["optional-dependencies"][extra]}
    text = (REPO / "environment.yml").read_text()
    body = text[text.index("dependencies:") :]
    listed = {
        _name(line)
        for line in body.splitlines()[1:]
        if line.strip().startswith("- ") and not line.strip().startswith(("- -", "- pip:"))
    }
    assert wanted - listed == set(), f"missing from environment.yml: {sorted(wanted - listed)}"
    assert "- -c constraints.txt" in body and "torch==" not in body  # the pins come from constraints.txt
