"""Compare the numbers two versions of the executed notebooks print, line by line, e.g. before and after a change of
numerics (bf16 -> float32), so that every changed figure can be listed with its value before and after.

    python scripts/compare_notebook_numbers.py --before HEAD~3                 # against the working tree's notebooks/
    python scripts/compare_notebook_numbers.py --before old_notebooks/ --after HEAD --only 01,03
    python scripts/compare_notebook_numbers.py --before HEAD~1 --markdown      # a table for a closing note

--before and --after each name a folder of .ipynb files or a git ref (its notebooks/ is read with git show); --after
defaults to notebooks/. Code cells are matched by index (a warning on stderr when a cell's source differs). Their text
outputs are compared: stdout, text/plain of results and displays (not object reprs such as "<Figure size ...>") and
simple text/html tables. Their numbers leave out those inside identifiers ("ae_25patches", "x1e3"), file names,
dimensions ("1360x510") and durations ("37 s", "2.0 CPU-min", "3 seconds"); progress-bar lines (tqdm's) are skipped.
A line whose numbers changed is printed as "NN_name cell K: <before>  ->  <after>", a line on one side only as added
or removed, then a count per notebook. Exit code 0 (it is a report), 2 on bad input.
"""

from __future__ import annotations

import argparse
import difflib
import html
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import NoReturn

ROOT = Path(__file__).resolve().parents[1]
WIDTH = 110  # longer lines are trimmed around their first differing number

# a number not glued to a word before or after it: 12, -3.5, 1,234, 2.5e-4, .5, but not "ae_25patches", "x1e3",
# "1360x510", "0x7f3a", "1.20.1"
NUMBER = re.compile(
    r"(?<![\w.])[-+]?(?:\d{1,3}(?:,\d{3})+(?:\.\d+)?|\d+(?:\.\d+)?|\.\d+)(?:[eE][-+]?\d+)?"
    r"(?!\d|\.\d|[\w.]*(?:_|[A-Za-z]\d)|\.[A-Za-z])"
)
FILE_NAME = re.compile(r"(?:[\w.$-]*/)*[\w-]+(?:\.[\w-]+)*\.[A-Za-z][A-Za-z0-9]{0,4}\b|(?:[\w.$-]*/){2,}[\w.-]*")
DURATION = re.compile(
    r"(?<![\w.])\d[\d.,]*(?:[eE][-+]?\d+)?\s?(?:CPU[- ])?"
    r"(?:s|secs?|seconds?|ms|min|mins|minutes?|h|hours?)\b",
    re.IGNORECASE,
)
PROGRESS = re.compile(r"\d+%\||[█▏▎▍▌▋▊▉]|\[\d+:\d+<|\b(?:s/it|it/s)\b")  # a tqdm bar: the line is left out
ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
OBJECT_REPR = re.compile(r"^<[^<>]*>$")


def fail(message: str) -> NoReturn:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _git(*args: str) -> str:
    run = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)
    if run.returncode != 0:
        fail(run.stderr.strip().splitlines()[-1] if run.stderr.strip() else f"git {' '.join(args)} failed")
    return run.stdout


def read_notebooks(source: str) -> dict[str, dict]:
    """{stem: notebook JSON} of a folder of .ipynb files or of a git ref's notebooks/."""
    folder = Path(source)
    if folder.is_dir():
        texts = {p.stem: (str(p), p) for p in sorted(folder.glob("*.ipynb"))}
    else:
        if (
            subprocess.run(
                ["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{source}^{{commit}}"],
                capture_output=True,
            ).returncode
            != 0
        ):
            fail(f"{source!r} is neither a folder nor a git ref")
        names = [n for n in _git("ls-tree", "--name-only", source, "notebooks/").split() if n.endswith(".ipynb")]
        texts = {Path(n).stem: (f"{source}:{n}", _git("show", f"{source}:{n}")) for n in names}
    notebooks = {}
    for stem, (where, text) in texts.items():
        try:
            notebooks[stem] = json.loads(text.read_text(encoding="utf-8") if isinstance(text, Path) else text)
        except (OSError, ValueError) as e:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
            fail(f"{where} is not a notebook: {e}")
    if not notebooks:
        fail(f"no notebooks in {source}")
    return notebooks


def _text(value) -> str:
    return "".join(value) if isinstance(value, list) else (value or "")


def html_table_text(markup: str) -> str | None:
    """A simple HTML table (one, not nested) as text: a line per row, its cells two spaces apart; else None."""
    if markup.count("<table") != 1:
        return None
    rows = []
    for row in re.findall(r"<tr\b.*?>(.*?)</tr>", markup, re.DOTALL | re.IGNORECASE):
        cells = re.findall(r"<t[hd]\b.*?>(.*?)</t[hd]>", row, re.DOTALL | re.IGNORECASE)
        rows.append("  ".join(html.unescape(re.sub(r"<[^>]+>", "", c)).strip() for c in cells))
    return "\n".join(rows)


def output_lines(cell: dict) -> list[str]:
    """The text lines of a code cell's outputs that may hold figures (no progress bars, timings or blank lines)."""
    texts = []
    for out in cell.get("outputs", []):
        kind, data = out.get("output_type"), out.get("data", {})
        if kind == "stream" and out.get("name") == "stdout":
            texts.append(_text(out.get("text")))
        elif kind in ("execute_result", "display_data"):
            table = html_table_text(_text(data.get("text/html"))) if "text/html" in data else None
            plain = _text(data.get("text/plain")).strip()
            texts.append(table if table is not None else "" if OBJECT_REPR.match(plain) else plain)
        elif kind == "error":
            texts.append(f"{out.get('ename')}: {out.get('evalue')}")
    lines = []
    for line in "\n".join(texts).splitlines():
        line = ANSI.sub("", line.split("\r")[-1]).rstrip()  # what a terminal shows after carriage returns
        if line.strip() and not PROGRESS.search(line):
            lines.append(line)
    return lines


def masked(line: str) -> str:
    """The line with its file names and durations ("37 s", "2.0 CPU-min") blotted out, at the same positions."""
    line = FILE_NAME.sub(lambda m: "\0" * len(m.group()), line)
    return DURATION.sub(lambda m: "\1" * len(m.group()), line)


def numbers(line: str) -> list[tuple[float, int]]:
    """The line's numbers (value, position)."""
    return [(float(m.group().replace(",", "")), m.start()) for m in NUMBER.finditer(masked(line))]


def skeleton(line: str) -> str:
    """The line without its numbers, file names, durations or spacing: lines differing only in figures share it."""
    text = re.sub("\0+", "<file>", re.sub("\1+", "<time>", NUMBER.sub("#", masked(line))))
    return " ".join(text.split())


def trim(line: str, at: int) -> str:
    if len(line) <= WIDTH:
        return line
    start = max(0, min(at - WIDTH // 3, len(line) - WIDTH))
    return ("…" if start else "") + line[start : start + WIDTH] + ("…" if start + WIDTH < len(line) else "")


def first_difference(before: str, after: str) -> tuple[int, int]:
    """Where each line's first differing number starts (or, lines of different text, their first differing char)."""
    if skeleton(before) == skeleton(after):
        for (vb, pb), (va, pa) in zip(numbers(before), numbers(after)):
            if vb != va:
                return pb, pa
    common = len(os.path.commonprefix([before, after]))
    return common, common


def compare_cell(before: list[str], after: list[str]) -> list[tuple[str, str | None, str | None]]:
    """[(kind, before line, after line)], kind "changed", "added" or "removed"; lines are aligned on their text
    without numbers, so a line whose figures alone changed is paired with its old self."""
    found = []
    matcher = difflib.SequenceMatcher(None, [skeleton(x) for x in before], [skeleton(x) for x in after], autojunk=False)
    for op, b0, b1, a0, a1 in matcher.get_opcodes():
        pairs = list(zip(before[b0:b1], after[a0:a1])) if op in ("equal", "replace") else []
        for b, a in pairs:
            if op == "replace" or [v for v, _ in numbers(b)] != [v for v, _ in numbers(a)]:  # replace: text differs
                pb, pa = first_difference(b, a)
                found.append(("changed", trim(b, pb), trim(a, pa)))
        found += [("removed", trim(b, 0), None) for b in before[b0 + len(pairs) : b1]]
        found += [("added", None, trim(a, 0)) for a in after[a0 + len(pairs) : a1]]
    return found


def compare_notebook(name: str, before: dict, after: dict) -> tuple[list[tuple], dict]:
    """The differences [(cell index, kind, before, after)] and the counts of one notebook; warnings on stderr."""
    cells_b, cells_a = before.get("cells", []), after.get("cells", [])
    if len(cells_b) != len(cells_a):
        warn(f"{name}: {len(cells_b)} cells before, {len(cells_a)} after (matched by index)")
    found, counts = [], dict(cells=0, changed=0, added=0, removed=0, identical=0, source=0)
    for k, (cb, ca) in enumerate(zip(cells_b, cells_a)):
        if cb.get("cell_type") != "code" or ca.get("cell_type") != "code":
            if (cb.get("cell_type") == "code") != (ca.get("cell_type") == "code"):
                warn(f"{name} cell {k}: a {cb.get('cell_type')} cell before, a {ca.get('cell_type')} cell after")
            continue
        if _text(cb.get("source")) != _text(ca.get("source")):
            warn(f"{name} cell {k}: source differs")
            counts["source"] += 1
        diffs = compare_cell(output_lines(cb), output_lines(ca))
        counts["cells"] += 1
        counts["identical"] += not diffs
        for kind, b, a in diffs:
            counts[kind] += 1
            found.append((k, kind, b, a))
    for k in range(min(len(cells_b), len(cells_a)), max(len(cells_b), len(cells_a))):
        side, cell = ("before", cells_b[k]) if k < len(cells_b) else ("after", cells_a[k])
        if cell.get("cell_type") == "code" and output_lines(cell):
            warn(f"{name} cell {k}: only {side}, its outputs not compared")
    return found, counts


def warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


def report_text(results: dict, before: str, after: str) -> str:
    out = []
    for name, (found, _) in results.items():
        for k, kind, b, a in found:
            what = f"{b}  ->  {a}" if kind == "changed" else f"{kind}: {b if a is None else a}"
            out.append(f"{name} cell {k}: {what}")
    out += ["" if out else "no printed number changed", f"summary ({before} -> {after}):"]
    width = max(len(n) for n in results)
    out.append(
        f"  {'notebook':<{width}}  cells compared  lines changed  added  removed  cells identical  sources changed"
    )
    for name, (_, c) in results.items():
        out.append(
            f"  {name:<{width}}  {c['cells']:14d}  {c['changed']:13d}  {c['added']:5d}  {c['removed']:7d}  "
            f"{c['identical']:15d}  {c['source']:15d}"
        )
    return "\n".join(out)


def report_markdown(results: dict, before: str, after: str) -> str:
    cell = lambda s: "" if s is None else "`" + " ".join(s.split()).replace("|", "\\|").replace("`", "'") + "`"
    rows = [
        (n, k, cell(b) or "— *(added)*", cell(a) or "— *(removed)*")
        for n, (f, _) in results.items()
        for k, _, b, a in f
    ]
    out = [f"Printed numbers, `{before}` -> `{after}`:", ""]
    if rows:
        out += ["| notebook | cell | before | after |", "|---|---:|---|---|"]
        out += [f"| {n} | {k} | {b} | {a} |" for n, k, b, a in rows]
    else:
        out.append("No printed number changed.")
    out += [
        "",
        "| notebook | cells compared | lines changed | added | removed | cells identical | sources changed |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    out += [
        f"| {n} | "
        + " | ".join(str(c[k]) for k in ("cells", "changed", "added", "removed", "identical", "source"))
        + " |"
        for n, (_, c) in results.items()
    ]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--before", required=True, help="a folder of .ipynb files or a git ref")
    parser.add_argument("--after", default=str(ROOT / "notebooks"), help="a folder or a git ref (default notebooks/)")
    parser.add_argument("--only", default="", help="comma-separated name prefixes, e.g. 01,03")
    parser.add_argument("--markdown", action="store_true", help="print a markdown table")
    parser.error = fail
    args = parser.parse_args(argv)
    before, after = read_notebooks(args.before), read_notebooks(args.after)
    prefixes = tuple(p.strip() for p in args.only.split(",") if p.strip())
    names = sorted(n for n in before.keys() | after.keys() if not prefixes or n.startswith(prefixes))
    if not names:
        fail(f"no notebook name starts with {args.only}")
    results = {}
    for name in names:
        if name not in before or name not in after:
            warn(f"{name}: only {'after' if name in after else 'before'}, not compared")
            continue
        results[name] = compare_notebook(name, before[name], after[name])
    if not results:
        fail("no notebook is on both sides")
    after_label = "notebooks/" if args.after == parser.get_default("after") else args.after
    print((report_markdown if args.markdown else report_text)(results, args.before, after_label))
    return 0


if __name__ == "__main__":
    sys.exit(main())
