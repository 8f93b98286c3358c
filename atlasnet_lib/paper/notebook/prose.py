"""Is every number the notebooks' prose states backed by something? A check that executes nothing.

A markdown cell's numbers (:func:`prose_numbers`) are checked against a pool of backing numbers:

- what the notebook's committed outputs print (:func:`printed_numbers`: stream text, and the ``text/plain``,
  ``text/markdown`` and ``text/html`` of results and displays);
- the notebook's own code (:func:`code_numbers`: a setting the code sets, ``steps=500``, is what the prose may quote);
- the library (:func:`library_numbers`): the paper's figures it holds (every ``PAPER_*`` constant of the package) and
  the settings of its presets (``atlasnet_lib.config.PRESETS``).

**The backing rule** (:func:`is_backed`): a prose number is backed when some pool number rounds to it at the
precision the prose writes it, i.e. lies within half a unit of its last written digit. "1.6" is backed by 1.57, 1.6
or 1.64; "50" by 50 or 50.2 but not by 49; "2,500" by 2500 but not by 2,550; "10⁻³" / "1e-3" (one significant
digit) by 0.001. A percentage is also backed by the fraction ("62.5 %" by ``mixing_until=0.625``). Signs are not
read: every number is compared by its absolute value. "~" / "≈" in front of a number is kept in its text but does not
widen the rule: the prose says which value it rounds.

**The exemptions** (:data:`EXEMPTIONS`, applied in order; each blanks its text, keeping offsets):

- code: fenced blocks and code spans;
- math: ``$...$``, ``$$...$$``, ``\\(...\\)``, ``\\[...\\]``, LaTeX environments;
- link: link targets, URLs, HTML tags and comments, file paths ("benchmarks/refine.py");
- numbering: of headings ("## 2. Fit", "# 00 · Theory") and of ordered-list items;
- reference: "section 4.2", "Table 1", "Fig. 3", "Eq. (2)", "Proposition 1", "notebook 03", "cell 7"; after a plural,
  a list ("Tables 1 and 2", "sections 4.2–4.4");
- version: a package name before a dotted number ("torch 2.13"), "v2", "version 4", three dotted parts;
- year: in a citation ("Kovalsky et al. 2016", "CVPR 2018", "(2016)");
- unit: a power of ten after a multiplication sign ("×10³", "(×10)", "x1e3").

Besides those, digits glued to a letter or underscore are part of a name, not a number (:func:`_is_name`: "3D",
"bf16", "ae_25patches", "ResNet-18", "2-D", "03_humans.ipynb"); "25-patch" and "2,500-point" are numbers.
Spelled-out numbers ("two patches") are words, not numbers. Small integers are not exempt: "1 patch" or "K = 10" must
be backed like any other number (the code that sets them usually does).
"""

from __future__ import annotations

import ast
import bisect
import dataclasses
import functools
import html
import importlib.resources
import io
import json
import re
import tokenize
from collections.abc import Callable
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path

from ...config import PRESETS

__all__ = [
    "Number",
    "Unbacked",
    "Report",
    "EXEMPTIONS",
    "prose_numbers",
    "printed_numbers",
    "code_numbers",
    "library_numbers",
    "is_backed",
    "check",
    "check_notebook",
]

_SUPERSCRIPTS = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹⁻⁺−", "0123456789-+-")
_POWER = r"10(?:\^\{?[-−+]?\d+\}?|[⁻⁺]?[⁰¹²³⁴⁵⁶⁷⁸⁹]+)"  # 10³, 10⁻³, 10^-3 (outside math)
_NUMBER = re.compile(
    r"(?P<approx>[~≈]\s?)?"
    r"(?P<num>\d+(?:\.\d+)?[eE][-+−]?\d+"  # 1e-3, 9.35e-04
    rf"|{_POWER}"
    r"|\d{1,3}(?:,\d{3})+(?:\.\d+)?"  # 2,500 (prose, printed)
    r"|\d+(?:_\d{3})+"  # 10_000 (code)
    r"|\d+(?:\.\d+)?)"
    r"(?P<pct>\s?%)?"
)
# A power of ten right after a multiplication sign is the unit a figure is written in, not a figure.
_UNIT_MARKER = re.compile(rf"(?:×\s?|(?<![A-Za-z])x)(?:{_POWER}|10|1e[-+−]?\d+)(?!\d|[.,]\d)")

# A reference names one section, table, ...; a plural one ("Tables 1 and 2", "sections 4.2–4.4") a list of them.
_REF_ONE = r"(?:section|§|table|fig\.|figure|eq\.|equation|proposition|notebook|cell|appendix|chapter)"
_REF_MANY = r"(?:sections|§§|tables|figs\.|figures|eqs\.|equations|propositions|notebooks|cells|chapters)"
_REF_NUM = r"\(?\d+(?:\.\d+)*[a-z]?(?!\w|,\d)\)?"
_REF_LIST = rf"{_REF_NUM}(?:(?:[ \t]*(?:,|and|or|&|to)[ \t]*|[–-]){_REF_NUM})*"
_PACKAGES = (
    r"(?:python|torch|pytorch|numpy|scipy|jupyterlab|jupyter|ipywidgets|ipykernel|nbformat|k3d|cuda"
    r"|trimesh|pymeshlab|libigl|xatlas|matplotlib|pillow|anny|ruff|pytest)"
)  # + a dotted version

_LIST_ITEM = re.compile(r"[ \t]*(?P<x>\d+)[.)][ \t]")


def _list_numbering(text: str) -> str:
    """The text with the numbers of ordered-list items blanked. As in CommonMark, a line "8. The ..." continuing a
    paragraph is not an item (a wrapped sentence that ends in a number): a list starts with 1, after a blank line,
    or goes on from an item or its indented continuation."""
    lines = text.split("\n")
    in_list = False
    for i, line in enumerate(lines):
        m = _LIST_ITEM.match(line)
        previous = lines[i - 1] if i else ""
        if m and (m.group("x") == "1" or not previous.strip() or in_list):
            lines[i] = _blank(m) + line[m.end() :]
            in_list = True
        elif line.strip() and not line[:1].isspace() and not previous.strip():
            in_list = False  # a paragraph after a blank line ends the list
    return "\n".join(lines)


# (kind, pattern or function of the text): each match (or its group "x") is blanked before numbers are read, in
# this order (code first: a code span may hold a "$" or a "*").
EXEMPTIONS: list[tuple[str, re.Pattern | Callable[[str], str]]] = [
    ("code", re.compile(r"^[ \t]*(```|~~~).*?^[ \t]*\1", re.S | re.M)),
    ("code", re.compile(r"(?P<t>`+)(?!`).+?(?<!`)(?P=t)(?!`)", re.S)),
    ("math", re.compile(r"\$\$.+?\$\$|\\\[.+?\\\]|\\\(.+?\\\)|\\begin\{(\w+\*?)\}.*?\\end\{\1\}", re.S)),
    ("math", re.compile(r"\$(?!\s)[^$\n]+?(?<!\s)\$(?!\d)")),
    ("link", re.compile(r"\]\([^)]*\)|^[ \t]*\[[^\]]+\]:[ \t]*\S+", re.M)),
    ("link", re.compile(r"<!--.*?-->|</?[A-Za-z][^<>\n]*>|https?://\S+|www\.\S+|&#?\w+;", re.S)),
    ("link", re.compile(r"(?<![^\s(\[\"'])(?:\.{0,2}/|[\w.~-]*[A-Za-z_~][\w.~-]*/)\S*")),
    ("markup", re.compile(r"\*+")),  # emphasis, so that "**section 3**" reads as "section 3"
    # "## 2. Fit", "# 00 · Theory", "## 4.2 — Results"; not "## 2,500 or 250 points" nor "## 25 patches"
    ("numbering", re.compile(r"^[ \t]{0,3}#{1,6}[ \t]+(?P<x>\d+(?:\.\d+)*)(?=\.[ \t]|\.?[ \t]+[·—–:|-][ \t])", re.M)),
    ("numbering", _list_numbering),
    ("reference", re.compile(rf"(?i)(?<!\w){_REF_ONE}[ \t]*{_REF_NUM}")),
    ("reference", re.compile(rf"(?i)(?<!\w){_REF_MANY}[ \t]*{_REF_LIST}")),
    (
        "version",
        re.compile(
            rf"(?i)(?<![\w.])(?:{_PACKAGES}\s?\d+(?:\.\d+)+|(?:versions?|release|v)\s?\d+(?:\.\d+)*"
            r"|\d+\.\d+\.\d+(?:\.\d+)*)(?!,\d)"
        ),
    ),
    (
        "year",
        re.compile(
            r"(?:et al\.?,?\s*(?:[A-Z][\w-]*\s+)?\(?|(?<!\w)[A-Z][A-Za-z]*[A-Z]\s+\(?)"
            r"(?P<x>(?:19|20)\d\d)[a-z]?(?!\w)"
        ),
    ),
    ("year", re.compile(r"\((?P<x>(?:19|20)\d\d)[a-z]?\)")),
    ("unit", _UNIT_MARKER),
]


@dataclass(frozen=True)
class Number:
    """A number as a text states it: ``text`` as written, its absolute ``value`` and the ``quantum`` of its last
    written digit (0.01 for "1.56", 1 for "2,500", 0.001 for "10⁻³"); ``percent`` if a % follows it; ``start`` is its
    offset in the text it was read from."""

    text: str
    value: Decimal
    quantum: Decimal
    percent: bool = False
    start: int = 0


@dataclass(frozen=True)
class Unbacked:
    """A prose number that nothing backs: the cell's index in the notebook, the number as written, its sentence."""

    cell: int
    text: str
    excerpt: str


@dataclass
class Report:
    """One notebook's check: how many prose numbers were checked, and the ones no output, code or library value
    backs."""

    path: Path
    checked: int = 0
    unbacked: list[Unbacked] = field(default_factory=list)


def _blank(match: re.Match) -> str:
    """The match with its exempt part (group "x" if the pattern has one, else all of it) turned into spaces, newlines
    kept, so that offsets into the masked text are offsets into the original."""
    whole = match.group(0)
    a, b = match.span("x") if "x" in match.re.groupindex else match.span()
    a, b = a - match.start(), b - match.start()
    return whole[:a] + re.sub(r"[^\n]", " ", whole[a:b]) + whole[b:]


def _mask(text: str, kinds: tuple[str, ...] | None = None) -> str:
    """The text with every exemption (or only those of ``kinds``) blanked out."""
    for kind, pattern in EXEMPTIONS:
        if kinds is None or kind in kinds:
            text = pattern.sub(_blank, text) if isinstance(pattern, re.Pattern) else pattern(text)
    return text


def _is_name(text: str, start: int, end: int) -> bool:
    """Whether the digits text[start:end] are part of a name rather than a number: glued to a letter or underscore
    ("3D", "bf16", "ae_25patches", "x1e3"), after a letter and a hyphen or dot ("ResNet-18", "rank-2"), or a
    dimension ("2-D", "3-D"). A multiplier "2x" and a compound adjective "25-patch" stay numbers."""
    before, after = text[start - 1 : start], text[end : end + 1]
    if before.isalnum() or before == "_":
        return True
    if before in "-." and before and text[start - 2 : start - 1].isalpha():
        return True
    if after == "_" or (after.isalpha() and not (after == "x" and not text[end + 1 : end + 2].isalnum())):
        return True
    return after == "-" and text[end + 1 : end + 2].isupper() and not text[end + 2 : end + 3].isalpha()


def _normalise(num: str) -> str:
    """A number's digits as Python's Decimal reads them: no thousands separators, superscripts and powers of ten
    written as 1e<k> ("2,500" -> "2500", "10⁻³" -> "1e-3", "10^{-4}" -> "1e-4")."""
    if re.fullmatch(_POWER, num):
        return "1e" + num[2:].strip("^{}").translate(_SUPERSCRIPTS)
    return num.replace(",", "").replace("_", "").translate(_SUPERSCRIPTS)


def _quantum(normalised: str) -> Decimal:
    """The unit of the last written digit: 0.01 for "1.56", 1 for "2500", 1e-5 for "9.4e-4"."""
    mantissa, _, exponent = normalised.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return Decimal(1).scaleb(int(exponent or 0) - decimals)


def _numbers(text: str) -> list[Number]:
    """Every number of an already masked text, names (:func:`_is_name`) left out."""
    found = []
    for m in _NUMBER.finditer(text):
        if _is_name(text, m.start("num"), m.end("num")):
            continue
        digits = _normalise(m.group("num"))
        found.append(
            Number(
                text=m.group(0).strip(),
                value=abs(Decimal(digits)),
                quantum=_quantum(digits),
                percent=bool(m.group("pct")),
                start=m.start(),
            )
        )
    return found


def prose_numbers(markdown: str) -> list[Number]:
    """The numbers a markdown cell states, exemptions (:data:`EXEMPTIONS`) and names left out, in order."""
    return _numbers(_mask(markdown))


def _text(value) -> str:
    """A notebook field as one string (nbformat keeps multi-line fields either as a string or a list of lines)."""
    return "".join(value) if isinstance(value, list) else (value or "")


def _html_text(markup: str) -> str:
    """The visible text of HTML output: scripts and styles dropped, tags removed, entities decoded."""
    markup = re.sub(r"(?is)<(script|style)\b.*?</\1\s*>", " ", markup)
    return html.unescape(re.sub(r"<[^>]*>", " ", markup))


def _output_texts(output) -> list[str]:
    """The texts an output shows a reader. Images have none; a widget view's and an image's text/plain is only the
    repr of the object (``<Figure size 1200x500 with 2 Axes>``, ``VBox(children=...)``), so it is skipped."""
    kind = output.get("output_type")
    if kind == "stream":
        return [_text(output.get("text"))]
    if kind not in ("execute_result", "display_data"):
        return []  # errors: a traceback is not a result
    data = output.get("data", {})
    if any(key.startswith("application/vnd.jupyter.widget") for key in data):
        return []
    texts = [_text(data[key]) for key in ("text/markdown",) if key in data]
    if "text/html" in data:
        texts.append(_html_text(_text(data["text/html"])))
    plain = _text(data.get("text/plain"))
    if plain and not any(key.startswith("image/") for key in data) and not plain.startswith("<Figure size"):
        texts.append(plain)
    return texts


def printed_numbers(nb) -> set[str]:
    """Every number the notebook's code cells print, normalised (:func:`_normalise`: "2,500" -> "2500"). Names and
    unit markers ("x1e3", "×10³") are left out, as in prose; everything else a reader sees counts."""
    found: set[str] = set()
    for cell in nb["cells"]:
        for output in cell.get("outputs", []) if cell.get("cell_type") == "code" else []:
            for text in _output_texts(output):
                found.update(str(n.value) for n in _numbers(_mask(text, ("unit",))))
    return found


def _without_comments(source: str) -> str:
    """Python source with its comments blanked: a comment is prose, not a setting. IPython syntax that tokenize
    rejects (``!pip``, ``%%time``) leaves the source as it is."""
    try:
        tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    except (tokenize.TokenError, SyntaxError, IndentationError):
        return source
    lines = source.splitlines(keepends=True)
    for tok in (t for t in tokens if t.type == tokenize.COMMENT):
        (row, col), width = tok.start, len(tok.string)
        lines[row - 1] = lines[row - 1][:col] + " " * width + lines[row - 1][col + width :]
    return "".join(lines)


def code_numbers(nb) -> set[str]:
    """Every number in the source of the notebook's code cells (comments excluded), normalised: the settings the
    notebook itself chooses (``steps = 150 if QUICK else 1500``, ``widths=(32, 32)``, ``10_000``)."""
    found: set[str] = set()
    for cell in nb["cells"]:
        if cell.get("cell_type") == "code":
            source = _without_comments(_text(cell.get("source")))
            found.update(str(n.value) for n in _numbers(source))
    return found


def _constants(node: ast.AST) -> set[str]:
    """The int and float literals anywhere in an expression (booleans are not numbers)."""
    return {
        repr(abs(n.value))
        for n in ast.walk(node)
        if isinstance(n, ast.Constant) and isinstance(n.value, int | float) and not isinstance(n.value, bool)
    }


def _paper_numbers(package: Path) -> set[str]:
    """The numbers of every module-level ``PAPER_*`` constant in the package's source (read, not imported): the
    paper's tables and figures the library holds (reproduce.PAPER_TABLE1, PAPER_FAUST, ...)."""
    found: set[str] = set()
    for path in sorted(package.rglob("*.py")):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.Assign):
                targets = node.targets
            elif isinstance(node, ast.AnnAssign) and node.value is not None:
                targets = [node.target]
            else:
                continue
            if any(isinstance(t, ast.Name) and t.id.startswith("PAPER_") for t in targets):
                found |= _constants(node.value)
    return found


def _preset_numbers() -> set[str]:
    """The numeric settings of every preset (atlasnet_lib.config.PRESETS): each field's value, tuples element-wise."""
    found: set[str] = set()
    for config in PRESETS.values():
        for f in dataclasses.fields(config):
            value = getattr(config, f.name)
            for v in value if isinstance(value, tuple) else (value,):
                if isinstance(v, int | float) and not isinstance(v, bool):
                    found.add(repr(abs(v)))
    return found


@functools.lru_cache(maxsize=1)
def library_numbers() -> frozenset[str]:
    """The library's numbers that prose may quote without printing them: the paper's (``PAPER_*``) and the presets'."""
    package = Path(str(importlib.resources.files("atlasnet_lib")))  # the installed package's source, in a clone or not
    return frozenset(_paper_numbers(package) | _preset_numbers())


def is_backed(number: Number, pool: list[Decimal]) -> bool:
    """Whether some value of the sorted ``pool`` rounds to ``number`` at its written precision (within half its
    quantum); a percentage may also be backed by its fraction (62.5 % by 0.625)."""
    half = number.quantum / 2
    targets = [(number.value, half)] + ([(number.value / 100, half / 100)] if number.percent else [])
    for value, tol in targets:
        i = bisect.bisect_left(pool, value - tol)
        if i < len(pool) and pool[i] <= value + tol:
            return True
    return False


def _excerpt(source: str, start: int, width: int = 110) -> str:
    """The sentence around offset ``start``, whitespace collapsed, cut to about ``width`` characters around it."""
    ends = [m.end() for m in re.finditer(r"(?<=[.!?:;])\s+(?=[A-Z*`(\"])|\n[ \t]*\n", source)]
    lo = max([e for e in ends if e <= start], default=0)
    hi = min([e for e in ends if e > start], default=len(source))
    a, b = max(lo, start - width // 2), min(hi, start + width // 2)
    text = " ".join(source[a:b].split())
    return ("…" if a > lo else "") + text + ("…" if b < hi else "")


def check_notebook(path: str | Path) -> Report:
    """Check every number of a notebook file's markdown cells (:func:`check`); the file is read as JSON, not run."""
    path = Path(path)
    return check(json.loads(path.read_text(encoding="utf-8")), path)


def check(nb, path: str | Path = "<notebook>") -> Report:
    """Check every number of a notebook's markdown cells against its outputs, its code and the library's numbers.
    ``nb`` is the notebook as a dict (its JSON, or an nbformat NotebookNode)."""
    strings = printed_numbers(nb) | code_numbers(nb) | library_numbers()
    pool = sorted(Decimal(s) for s in strings)
    report = Report(path=Path(path))
    for index, cell in enumerate(nb["cells"]):
        if cell.get("cell_type") != "markdown":
            continue
        source = _text(cell.get("source"))
        for number in prose_numbers(source):
            report.checked += 1
            if not is_backed(number, pool):
                report.unbacked.append(Unbacked(index, number.text, _excerpt(source, number.start)))
    return report
