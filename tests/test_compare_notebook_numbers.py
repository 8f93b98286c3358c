"""scripts/compare_notebook_numbers.py on small synthetic notebooks: a changed figure is listed with its value before
and after, an unchanged notebook reports nothing, progress bars and timings are not figures."""

import importlib.util
from pathlib import Path

import nbformat
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location(
        "compare_notebook_numbers", REPO / "scripts" / "compare_notebook_numbers.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _write(folder: Path, *outputs: str, progress: str = "") -> Path:
    """01_demo.ipynb: a markdown cell, then one code cell per output text (stdout), progress on stderr."""
    folder.mkdir()
    nb = nbformat.v4.new_notebook()
    nb.cells.append(nbformat.v4.new_markdown_cell("# demo"))
    for i, text in enumerate(outputs):
        cell = nbformat.v4.new_code_cell(f"print({i})")
        cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text=text)]
        if progress:
            cell.outputs.append(nbformat.v4.new_output("stream", name="stderr", text=progress))
        nb.cells.append(cell)
    nbformat.write(nb, folder / "01_demo.ipynb")
    return folder


def test_a_changed_number_is_reported_with_before_and_after(script, tmp_path, capsys):
    before = _write(tmp_path / "before", "ae_25patches: test CD x1e3 = 3.43 on 2,500 points\nsteps 100\n")
    after = _write(tmp_path / "after", "ae_25patches: test CD x1e3 = 3.51 on 2,500 points\nsteps 100\nnew 7\n")
    assert script.main(["--before", str(before), "--after", str(after)]) == 0
    out = capsys.readouterr().out
    assert (
        "01_demo cell 1: ae_25patches: test CD x1e3 = 3.43 on 2,500 points  ->  "
        "ae_25patches: test CD x1e3 = 3.51 on 2,500 points"
    ) in out
    assert "01_demo cell 1: added: new 7" in out
    assert "steps 100" not in out
    assert script.main(["--before", str(before), "--after", str(after), "--markdown"]) == 0
    assert "| 01_demo | 1 | `ae_25patches: test CD x1e3 = 3.43 on 2,500 points` |" in capsys.readouterr().out


def test_an_unchanged_notebook_reports_nothing(script, tmp_path, capsys):
    text = "network  steps  test CD x1e3\nae_1patch  21000  4.51\n"
    before = _write(tmp_path / "before", text, "1,234 shapes\n")
    after = _write(tmp_path / "after", text, "1234 shapes\n")  # the same number, written without its separator
    assert script.main(["--before", str(before), "--after", str(after)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("no printed number changed")
    assert "cell " not in out
    with pytest.raises(SystemExit) as exit:
        script.main(["--before", str(before), "--after", str(after), "--only", "02"])
    assert exit.value.code == 2
    assert capsys.readouterr().err == "error: no notebook name starts with 02\n"


def test_progress_bars_and_timings_are_not_figures(script, tmp_path, capsys):
    before = _write(
        tmp_path / "before",
        "refining:  40%|████      | 2/5 [00:03<00:04,  1.5s/it]\r"
        "refining: 100%|██████████| 5/5 [00:07<00:00,  1.4s/it]\n"
        "fitted in 12.5 seconds (2.0 CPU-min): CD 4.40\n",
        progress="refining: 100%|██████████| 5/5 [00:07<00:00,  1.4s/it]\n",
    )
    after = _write(
        tmp_path / "after",
        "refining: 100%|██████████| 5/5 [00:09<00:00,  1.9s/it]\nfitted in 17.1 seconds (2.6 CPU-min): CD 4.40\n",
        progress="refining: 100%|██████████| 5/5 [00:09<00:00,  1.9s/it]\n",
    )
    assert script.main(["--before", str(before), "--after", str(after)]) == 0
    assert capsys.readouterr().out.startswith("no printed number changed")
