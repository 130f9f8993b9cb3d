"""The golden-model comparison notebook (``notebooks/compare.ipynb``, ``make notebook``).

The notebook is executed headless exactly as ``make notebook`` does
(``notebooks/run.py`` in a subprocess, its own Jupyter folders, a kernel of this
interpreter): every cell must run, which includes its assertion that the RTL (the
small-configuration core under Verilator) and the fixed-point model agree on every
result beat.  Run time: see ``notebooks/README.md`` (a few minutes on the 2-core
machine, the Verilator build of the small core included; that build is reused while
the core's Verilog is unchanged).
Also: the notebook is kept without outputs, and a failing cell gives exit status 1 and
a one-line error naming the cell.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parent.parent
RUN = ROOT / "notebooks" / "run.py"
NOTEBOOK = ROOT / "notebooks" / "compare.ipynb"


def run(*args, timeout=1200):
    return subprocess.run([sys.executable, str(RUN), *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def test_notebook_kept_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "no code cells"
    for c in code:
        assert c.outputs == [] and c.execution_count is None, (
            f"cell {nb.cells.index(c) + 1} has outputs: clear them before committing")


def test_failing_cell_is_one_line_error(tmp_path):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("a failing notebook"),
                                         nbformat.v4.new_code_cell("x = 1"),
                                         nbformat.v4.new_code_cell("assert x == 2, 'x is 1'")])
    path = tmp_path / "bad.ipynb"
    nbformat.write(nb, path)
    p = run(path, "--out", tmp_path / "out", timeout=300)
    assert p.returncode == 1
    lines = p.stderr.strip().splitlines()
    assert lines == ["notebook: bad: cell 3 (assert x == 2, 'x is 1') failed: "
                     "AssertionError: x is 1"], p.stderr
    assert (tmp_path / "out" / "bad.html").exists()


def test_compare_notebook_executes(tmp_path):
    out = tmp_path / "notebook"
    p = run("--out", out)
    assert p.returncode == 0, p.stderr.strip()[-2000:]
    html = (out / "compare.html").read_text()
    nb = nbformat.read(out / "compare.ipynb", as_version=4)
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.outputs if o.get("output_type") == "stream")
    m = re.search(r"RTL and fixed-point model agree on ([\d,]+) of ([\d,]+) result beats", text)
    assert m, "no agreement line in the notebook's output"
    got, total = (int(g.replace(",", "")) for g in m.groups())
    assert got == total > 0
    assert html.count("image/png") >= 5, "figures missing from the HTML"
    assert "whole notebook" in html
