"""The example notebooks execute end to end (nbclient), with shortened durations."""
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SHORTEN = {"DURATION = 2.0": "DURATION = 0.5", "DURATION = 1.0": "DURATION = 0.5", "N_TRIALS = 60": "N_TRIALS = 10"}


@pytest.mark.parametrize("name", ["capsule_in_python", "catheter_in_python", "tracking_design", "custom_controller"])
def test_notebook_runs(name, tmp_path):
    nb = nbformat.read(EXAMPLES / f"{name}.ipynb", as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            for a, b in SHORTEN.items():
                cell.source = cell.source.replace(a, b)
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
