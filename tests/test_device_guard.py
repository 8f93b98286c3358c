"""Device-agnostic code where networks' outputs are handled, checked statically (no GPU runs here): every
``.numpy()`` goes through ``.cpu()`` (a CUDA tensor has no numpy view), and no ``"cpu"`` string puts data on the
CPU -- it may only be an argument default (``device="cpu"``, argparse's ``default="cpu"``), a comparison that
asks where a tensor is (``x.device.type == "cpu"``) or an attribute name (``hasattr(x, "cpu")``)."""

import ast
from pathlib import Path

import atlasnet_lib

LIB = Path(atlasnet_lib.__file__).parent  # the code under test: the checkout, or an installed wheel
# The modules that receive tensors from a network (or check / convert them).
MODULES = [
    "models.py",
    "meshing.py",
    "losses.py",
    "metrics.py",
    "checks.py",
    "training.py",
    "refine.py",
    "paper/reproduce.py",
    "paper/correspondence_benchmark.py",
    "paper/distortion_study.py",
    "paper/cli.py",
    "correspondences.py",
    "parameterization.py",
    "cli.py",
    "inputs.py",
    "viewer.py",
    "api.py",
    "orientation.py",
]


def _through_cpu(node: ast.AST) -> bool:
    """Whether a receiver chain (calls, attributes, subscripts: ``x[0].detach().cpu().double()``) calls ``.cpu()``."""
    while True:
        if isinstance(node, ast.Call):
            if isinstance(node.func, ast.Attribute) and node.func.attr == "cpu":
                return True
            node = node.func
        elif isinstance(node, (ast.Attribute, ast.Subscript)):
            node = node.value
        else:
            return False


def _operands(node: ast.AST) -> list[ast.AST]:
    """A comparison operand and, for ``in ("cpu", "cuda")``, the elements of its literal tuple / list / set."""
    return [node, *node.elts] if isinstance(node, (ast.Tuple, ast.List, ast.Set)) else [node]


def device_violations(source: str, filename: str) -> list[str]:
    """``file:line: problem`` for each ``.numpy()`` not on a ``.cpu()`` chain and each misplaced ``"cpu"``."""
    tree = ast.parse(source, filename)
    allowed: set[int] = set()  # ids of the "cpu" constants in an allowed position
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            for default in (*node.args.defaults, *node.args.kw_defaults):
                if default is not None:
                    allowed |= {id(n) for n in ast.walk(default)}
        elif isinstance(node, ast.Call):
            allowed |= {id(kw.value) for kw in node.keywords if kw.arg == "default"}
            if isinstance(node.func, ast.Name) and node.func.id in ("hasattr", "getattr") and len(node.args) > 1:
                allowed.add(id(node.args[1]))
        elif isinstance(node, ast.Compare):
            allowed |= {id(n) for side in (node.left, *node.comparators) for n in _operands(side)}
        elif isinstance(node, ast.ClassDef):  # a dataclass field's default: device: str = "cpu"
            allowed |= {
                id(n)
                for item in node.body
                if isinstance(item, ast.AnnAssign) and item.value is not None
                for n in ast.walk(item.value)
            }
    problems = []
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "numpy"
            and not node.args
            and not _through_cpu(node.func.value)
        ):
            problems.append((node.lineno, node.col_offset, ".numpy() without .cpu() first"))
        elif isinstance(node, ast.Constant) and node.value == "cpu" and id(node) not in allowed:
            problems.append((node.lineno, node.col_offset, 'literal "cpu" device (take device= or follow the inputs)'))
    return [f"{filename}:{line}: {problem}" for line, _, problem in sorted(problems)]


def test_model_output_modules_are_device_agnostic():
    problems = [p for name in MODULES for p in device_violations((LIB / name).read_text(), f"atlasnet_lib/{name}")]
    assert not problems, "\n".join(problems)


def test_the_guard_catches_planted_mistakes_and_allows_defaults_and_comparisons():
    planted = """
def mesh(model, x, device="cpu", *, where: str = "cpu"):
    a = model(x).numpy()
    b = model(x)[0].detach().cpu().double().numpy()
    c = x.to("cpu")
    if x.device.type == "cpu" or x.device.type in ("cpu", "cuda") or hasattr(x, "cpu"):
        parser.add_argument("--device", default="cpu")
    return torch.device("cpu"), x.numpy().astype("f4")
"""
    assert device_violations(planted, "planted.py") == [
        "planted.py:3: .numpy() without .cpu() first",
        'planted.py:5: literal "cpu" device (take device= or follow the inputs)',
        'planted.py:8: literal "cpu" device (take device= or follow the inputs)',
        "planted.py:8: .numpy() without .cpu() first",
    ]
