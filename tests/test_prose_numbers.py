"""Every number the notebooks' markdown states is backed by their printed outputs, their code, the paper's figures
the library holds or the presets' settings (atlasnet_lib.paper.notebook.prose). Nothing is executed: the committed
notebooks are read as JSON."""

from decimal import Decimal

import nbformat
import pytest
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook, new_output

from atlasnet_lib.paper.notebook import NOTEBOOK_DIR
from atlasnet_lib.paper.notebook.prose import Number, check, check_notebook, is_backed, printed_numbers, prose_numbers

NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb"))


def _texts(markdown: str) -> list[str]:
    return [n.text for n in prose_numbers(markdown)]


def _notebook(markdown: str, printed: str, code: str = "print(summary)") -> nbformat.NotebookNode:
    """A notebook of one markdown cell and one code cell whose committed output is ``printed``."""
    cell = new_code_cell(code, outputs=[new_output("stream", name="stdout", text=printed)])
    return new_notebook(cells=[new_markdown_cell(markdown), cell])


@pytest.mark.checkout
def test_every_number_of_the_notebooks_prose_is_backed():
    reports = [check_notebook(path) for path in NOTEBOOKS]
    total = sum(r.checked for r in reports)
    for r in reports:
        print(f"{r.path.name}: {r.checked} numbers checked, {len(r.unbacked)} unbacked")
    print(f"all notebooks: {total} numbers checked")
    unbacked = [f"{r.path.name} cell {u.cell}: {u.text!r} in {u.excerpt!r}" for r in reports for u in r.unbacked]
    assert not unbacked, (
        f"{len(unbacked)} of the {total} numbers in the notebooks' prose are not printed by their "
        "outputs, set by their code, nor held by the library (PAPER_* or a preset):\n" + "\n".join(unbacked)
    )


@pytest.mark.checkout
def test_the_committed_notebooks_give_the_check_numbers_to_work_on():
    assert NOTEBOOKS, f"no numbered notebook in {NOTEBOOK_DIR}"
    for path in NOTEBOOKS:
        assert printed_numbers(nbformat.read(path, as_version=4)), f"{path.name}: its outputs print no number"
    # a notebook may say everything in words; the sequence as a whole must give the check numbers to check
    assert sum(check_notebook(path).checked for path in NOTEBOOKS) > 0


def test_a_planted_mismatch_is_reported_and_the_printed_number_backs_its_own():
    nb = _notebook("We trained on 50 bodies and reached 1.56.", "49 bodies, chamfer 1.56\n")
    report = check(nb)
    assert report.checked == 2
    assert [(u.cell, u.text) for u in report.unbacked] == [(0, "50")]
    assert "50 bodies" in report.unbacked[0].excerpt
    # 1.56 is also a paper figure (Table 1); the output alone backs it too
    assert is_backed(prose_numbers("1.56")[0], sorted(Decimal(s) for s in printed_numbers(nb)))


@pytest.mark.parametrize(
    "prose, printed, backed",
    [
        ("1.6", "1.57", True),
        ("1.6", "1.64", True),
        ("1.6", "1.66", False),
        ("1.56", "1.5", False),
        ("50", "50.2", True),
        ("50", "49", False),
        ("2,500", "2500", True),
        ("2,500", "2,550", False),
        ("62.5 %", "62.5", True),
        ("62.5 %", "0.625", True),
        ("Adam 10⁻³", "0.001", True),
        ("1e-2", "0.01", True),
        ("~30", "30.4", True),
        ("9.35e-04", "0.000935", True),
    ],
)
def test_a_printed_number_backs_the_prose_at_the_precision_the_prose_writes(prose, printed, backed):
    number = prose_numbers(prose)[0]
    assert is_backed(number, [Decimal(s) for s in printed_numbers(_notebook("", printed))]) is backed


@pytest.mark.parametrize(
    "kind, prose",
    [
        ("section reference", "as in section 4.2 and sections 4.3–4.4"),
        ("table reference", "Table 1 and Tables 2, 3"),
        ("figure and equation references", "Fig. 3, Figure 5a, Eq. (2), eq. 2, Proposition 1"),
        ("notebook and cell references", "notebook 03 measures it; cell 7 prints it"),
        ("inline math", "with $E_a = 1.9004$ and $10^{-2}$"),
        ("display math", "$$\\sigma_2 > 10^{-6}$$"),
        ("code span", "run `--set steps=500` on `ae_25patches`"),
        ("fenced code", "```\nsteps = 500\n```"),
        ("link target and URL", "[the table](../docs/table_3.md), <https://example.org/v2/1.5>, https://x.org/42"),
        ("file path", "see benchmarks/svr_2025/run.py"),
        ("year citation", "(AQP, Kovalsky et al. 2016), (Groueix et al., CVPR 2018), Rabinovich (2017)"),
        ("version", "torch 2.13, Python 3.11, JupyterLab 4.2, v2, version 5, 1.2.3"),
        ("HTML comment and tag", "<!-- 42 hidden --> <img width='31'>"),
        ("name", "3D, 2-D, bf16, ResNet-18, rank-2, ae_25patches, 03_humans.ipynb, R2N2"),
        ("unit marker", "Chamfer ×10³, Metro (×10), CD x1e3"),
        ("heading numbering", "## 2. Fit the patches\n# 00 · Theory"),
        ("list numbering", "Steps:\n\n1. load\n2. fit\n   then\n3. draw"),
    ],
)
def test_each_exemption_is_exempt_and_leaves_the_numbers_beside_it(kind, prose):
    assert _texts(prose + "\n\nand 7 more") == ["7"], kind


def test_numbers_are_read_as_written():
    assert _texts("2,500 points, ~30 % slower, 3.2 %, 10³, a 25-patch net, a 2-32-32-3 MLP, 24–27 min, 2x") == [
        "2,500",
        "~30 %",
        "3.2 %",
        "10³",
        "25",
        "2",
        "32",
        "32",
        "3",
        "24",
        "27",
        "2",
    ]
    assert _texts("## 2,500 or 250 points\n## 25 patches") == ["2,500", "250", "25"]  # not heading numbering
    assert _texts("just above\n8. That is all") == ["8"]  # a wrapped sentence, not a list item
    assert _texts("two patches, one sphere") == []  # words are not numbers
    assert _texts("Table 1 and 2 patches; Tables 1 and 2") == ["2"]  # a singular reference names one table
    assert _texts("anny 2,300 bodies, torch 2 runs") == ["2,300", "2"]  # a count after a name is not a version
    assert prose_numbers("1.56")[0] == Number("1.56", Decimal("1.56"), Decimal("0.01"), False, 0)


def test_printed_numbers_read_text_and_html_and_skip_images_and_widgets():
    outputs = [
        new_output(
            "display_data", data={"image/png": "iVBORw0KGgo=", "text/plain": "<Figure size 1200x500 with 2 Axes>"}
        ),
        new_output(
            "display_data",
            data={
                "application/vnd.jupyter.widget-view+json": {"model_id": "a1"},
                "text/plain": "VBox(children=(IntSlider(value=77),))",
            },
        ),
        new_output("display_data", data={"text/html": "<td style='width:31px'>4.86</td><script>x = 99</script>"}),
        new_output("execute_result", data={"text/plain": "2,500 points, CD x1e3 ×10³"}, execution_count=1),
        new_output("display_data", data={"text/markdown": "**3.43**"}),
        new_output("error", ename="ValueError", evalue="bad 12", traceback=["line 12"]),
    ]
    nb = new_notebook(cells=[new_code_cell("f()", outputs=outputs)])
    assert printed_numbers(nb) == {"4.86", "2500", "3.43"}
