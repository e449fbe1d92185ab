"""The notebooks run top to bottom (their code cells, in order, in the notebook's folder)."""

import json
import os
from pathlib import Path

import matplotlib
import pytest

pytestmark = pytest.mark.slow  # executes the notebooks

matplotlib.use("Agg")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path, monkeypatch):
    cells = json.loads(path.read_text())["cells"]
    code = ["".join(c["source"]) for c in cells if c["cell_type"] == "code"]
    assert code, f"{path.name} has no code cells"
    monkeypatch.chdir(path.parent)
    scope = {"__name__": "__notebook__"}
    for i, src in enumerate(code):
        try:
            exec(compile(src, f"{path.name}[cell {i}]", "exec"), scope)
        except Exception as e:  # name the cell that broke
            raise AssertionError(f"{path.name}: code cell {i} failed: {e!r}") from e
    import matplotlib.pyplot as plt

    plt.close("all")
    assert os.getcwd() == str(path.parent)
