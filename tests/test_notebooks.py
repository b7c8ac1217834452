"""Every notebook runs top to bottom on a small budget (GAILJAX_NOTEBOOK_BUDGET=small), so the
notebooks cannot rot. Outputs are not committed."""

import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
# a line each notebook prints only when its last steps worked
EXPECTED = {
    "01_quickstart": "compiled tree == scikit-learn on every state: True",
    "02_paper_reproduction": "next_state ",
    "03_your_own_policy": "on its own",
}


def test_there_are_the_three_notebooks_and_none_carries_outputs():
    names = [p.stem for p in NOTEBOOKS]
    assert names == ["01_quickstart", "02_paper_reproduction", "03_your_own_policy"]
    for path in NOTEBOOKS:
        cells = json.loads(path.read_text())["cells"]
        assert all(not c.get("outputs") for c in cells if c["cell_type"] == "code"), path.name


# slow: two minutes for the three; .ci/run's docs build executes every notebook at the same
# small budget (failing on any error) and then runs this test after the README's command
@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path, tmp_path, monkeypatch):
    monkeypatch.setenv("GAILJAX_NOTEBOOK_BUDGET", "small")
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    notebook = nbformat.read(path, as_version=4)
    client = NotebookClient(
        notebook,
        timeout=900,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()  # raises CellExecutionError, with the cell and traceback, if a cell fails
    outputs = [
        o.get("text", "") for c in notebook.cells if c.cell_type == "code" for o in c.outputs
    ]
    text = "".join(outputs)
    assert "Traceback" not in text
    assert EXPECTED[path.stem] in text
