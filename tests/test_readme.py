"""The front page: its Python example runs as written, and it stays a one-screen README (length, no history)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
pytestmark = pytest.mark.checkout

MAX_WORDS = 1300
# Words that belong to the story of earlier runs on particular machines, not to a newcomer's front page.
FORBIDDEN = re.compile(r"\b(hosts?|steal\w*|AMD|Intel)\b", re.IGNORECASE)
MONTHS = (
    "January|February|March|April|May|June|July|August|September|October|November|December|"
    "Jan|Feb|Mar|Apr|Jun|Jul|Aug|Sep|Sept|Oct|Nov|Dec"
)
DATES = re.compile(rf"\b(20\d\d-\d\d-\d\d|(?:{MONTHS})\.?\s+(?:\d{{1,2}}(?:st|nd|rd|th)?,?\s+)?(?:19|20)\d\d)\b")
ISSUES = re.compile(r"\bissues?\s+#?\d+|(?<![\w/&])#\d+\b", re.IGNORECASE)


def _text() -> str:
    return README.read_text(encoding="utf-8")


def _python_example(text: str) -> str:
    blocks = re.findall(r"^```python\n(.*?)^```", text, flags=re.DOTALL | re.MULTILINE)
    assert len(blocks) == 1, f"README.md: expected one ```python example, found {len(blocks)}"
    return blocks[0]


def test_readme_is_one_screen_without_history():
    text = _text()
    words = len(text.split())
    assert words <= MAX_WORDS, f"README.md has {words} words (at most {MAX_WORDS}): move details to docs/"
    for pattern, what in ((FORBIDDEN, "machine words"), (DATES, "calendar dates"), (ISSUES, "issue numbers")):
        found = sorted({m.group(0) for m in pattern.finditer(text)})
        assert not found, f"README.md has {what}: {found}"
    assert "<!-- timings:" in text and "<!-- /timings -->" in text, "README.md lost its timings block"


def test_readme_links_resolve():
    text = _text()
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if "://" in target:
            continue
        assert (REPO / target).exists(), f"README.md links to {target}, which does not exist"


@pytest.mark.slow
def test_readme_python_example_runs(tmp_path):
    root = Path(os.environ.get("ATLASNET_CHECKPOINTS") or REPO / "checkpoints" / "laptop")
    if not (root / "ae_25patches.pt").is_file():
        pytest.skip(f"no shipped checkpoints at {root}")
    from atlasnet_lib.data import data_root

    try:
        data_root()
    except FileNotFoundError as exc:
        pytest.skip(f"no CC0 object set: {exc}")
    code = _python_example(_text())
    script = tmp_path / "readme_example.py"
    script.write_text(code, encoding="utf-8")
    ran = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert ran.returncode == 0, f"the README's example failed:\n{ran.stdout[-2000:]}\n{ran.stderr[-4000:]}"
    for name in re.findall(r"\.save\(\s*\"([^\"]+)\"", code):  # what the example saves is there
        assert (tmp_path / name).exists(), f"the README's example did not write {name}"
