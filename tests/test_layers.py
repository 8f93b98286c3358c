"""The package's import structure: the library and the paper's reproduction in two wings, no import cycle in the
library (function-level imports included), and no dynamic import reaching the paper from the library. The layers
themselves are import-linter's contracts in pyproject.toml, checked by `lint-imports` in the test command."""

import ast
import importlib.util
import re
from pathlib import Path

import pytest

import atlasnet_lib

PACKAGE = Path(atlasnet_lib.__file__).parent
PAPER = "atlasnet_lib.paper"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _library_modules() -> dict[str, Path]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {name: path for name, path in modules.items() if not (name == PAPER or name.startswith(PAPER + "."))}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Every atlasnet_lib module that ``name`` imports, at its top or inside a function, as a module name."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = (
                    importlib.util.resolve_name("." * node.level + base, package)
                    if base
                    else importlib.util.resolve_name("." * node.level, package + ".x").rpartition(".")[0] or package
                )
            # `from pkg import sub` imports the submodule pkg.sub when there is one
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:  # `import a.b.c` of an attribute: the module that holds it
                target = target.rpartition(".")[0]
            if target.startswith("atlasnet_lib") and target != name:
                found.add(target)
    return found


def _graph(with_paper: bool = False) -> dict[str, set[str]]:
    everything = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    modules = everything if with_paper else _library_modules()
    return {name: _imports(name, path, set(everything)) for name, path in modules.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (a list of modules, the first repeated at the end), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_library_never_imports_the_paper_wing():
    offenders = {
        name: sorted(t for t in targets if t == PAPER or t.startswith(PAPER + "."))
        for name, targets in _graph().items()
    }
    assert not {k: v for k, v in offenders.items() if v}


@pytest.mark.parametrize("with_paper", [False, True], ids=["library", "library and paper"])
def test_no_import_cycle_even_through_function_level_imports(with_paper):
    # a package's __init__ re-exporting its submodules is not a cycle when they import each other through it
    graph = {
        name: {
            t
            for t in targets
            if not (name.startswith(t + ".") and (PACKAGE.parent / t.replace(".", "/") / "__init__.py").is_file())
        }
        for name, targets in _graph(with_paper).items()
    }
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_no_dynamic_import_reaches_the_paper_from_the_library():
    dynamic = re.compile(r"(import_module|__import__)\s*\(")
    hits = [
        f"{path.relative_to(PACKAGE.parent)}:{i}"
        for path in _library_modules().values()
        for i, line in enumerate(path.read_text().splitlines(), 1)
        if dynamic.search(line)
    ]
    assert hits == [], f"dynamic imports in the library (could reach atlasnet_lib.paper unseen): {hits}"


def test_the_cycle_finder_finds_a_planted_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_the_graph_sees_function_level_and_relative_imports(tmp_path):
    module = tmp_path / "atlasnet_lib" / "x.py"
    module.parent.mkdir()
    module.write_text("def f():\n    from .paper import figures\n    from . import models\n")
    known = {"atlasnet_lib.paper", "atlasnet_lib.paper.figures", "atlasnet_lib.models", "atlasnet_lib.x"}
    assert _imports("atlasnet_lib.x", module, known) == {"atlasnet_lib.paper.figures", "atlasnet_lib.models"}


def _function_level_imports(path: Path) -> list[tuple[int, str]]:
    """(line, source line) of each import inside a function, with the comment line above it or its own line."""
    source = path.read_text()
    lines = source.splitlines()
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in ast.walk(node):
                if isinstance(sub, (ast.Import, ast.ImportFrom)):
                    found.append((sub.lineno, lines[sub.lineno - 1]))
    return found


def _has_reason(lines: list[str], lineno: int) -> bool:
    """An import's reason: a comment on its line, or on the lines above it up to the first that is not an import."""
    if "#" in lines[lineno - 1]:
        return True
    i = lineno - 2
    while i >= 0 and lines[i].strip().startswith(("import ", "from ")):
        i -= 1
    return i >= 0 and lines[i].strip().startswith("#")


def test_every_function_level_import_of_the_library_says_why_it_is_not_at_the_top():
    missing = []
    for path in _library_modules().values():
        lines = path.read_text().splitlines()
        missing += [
            f"{path.relative_to(PACKAGE.parent)}:{n}: {text.strip()}"
            for n, text in _function_level_imports(path)
            if not _has_reason(lines, n)
        ]
    assert missing == [], "imports inside functions without a comment giving the reason:\n" + "\n".join(missing)
