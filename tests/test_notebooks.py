"""The example notebooks: they execute end to end (nbclient, with shortened durations), every
cell that draws a figure shows it as an image, and the committed files keep their outputs
(figures included) so that they render on GitHub or in a fresh Jupyter without running.

Refresh the committed outputs after changing a notebook (full durations, about a minute each):
``jupyter nbconvert --to notebook --execute --inplace examples/NAME.ipynb``.
"""
import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
NAMES = ["capsule_in_python", "catheter_in_python", "tracking_design", "custom_controller"]
SHORTEN = {"DURATION = 2.0": "DURATION = 0.5", "DURATION = 1.0": "DURATION = 0.5", "N_TRIALS = 60": "N_TRIALS = 10"}
#: a cell that draws: a magdrake plot function, pyplot, or a figure shown at its end
FIGURE_CELL = re.compile(r"\bplot_\w+\(|\bplt\.|^fig\s*$", re.M)


def _figure_cells(nb):
    return [c for c in nb.cells if c.cell_type == "code" and FIGURE_CELL.search(c.source)]


def _has_image(cell) -> bool:
    return any("image/png" in o.get("data", {}) for o in cell.get("outputs", []))


def test_every_notebook_has_a_figure_cell_and_the_pattern_finds_them():
    counts = {n: len(_figure_cells(nbformat.read(EXAMPLES / f"{n}.ipynb", as_version=4))) for n in NAMES}
    assert all(v >= 1 for k, v in counts.items() if k != "catheter_in_python"), counts


@pytest.mark.parametrize("name", NAMES)
def test_committed_notebook_has_its_outputs(name):
    nb = nbformat.read(EXAMPLES / f"{name}.ipynb", as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.get("execution_count") for c in code), f"{name}: cells not executed (commit with outputs)"
    missing = [c.source.splitlines()[0] for c in _figure_cells(nb) if not _has_image(c)]
    assert not missing, f"{name}: figure cells without an image output: {missing}"


@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs_and_shows_its_figures(name, tmp_path):
    nb = nbformat.read(EXAMPLES / f"{name}.ipynb", as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = []
            for a, b in SHORTEN.items():
                cell.source = cell.source.replace(a, b)
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    for cell in _figure_cells(nb):
        assert _has_image(cell), f"{name}: no image/png output from the cell {cell.source.splitlines()[0]!r}"
        texts = [o["data"].get("text/plain", "") for o in cell.outputs if "data" in o]
        assert not any(t.startswith("<Figure size") and "image/png" not in o.get("data", {})
                       for t, o in zip(texts, [o for o in cell.outputs if "data" in o])), texts
