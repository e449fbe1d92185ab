"""The notebooks run top to bottom (their code cells, in order, in the notebook's folder)."""

import json
import os
from pathlib import Path

import matplotlib
import pytest

pytestmark = pytest.mark.slow  # executes the notebooks

matplotlib.use("Agg")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def _knobs(name: str, tmp_path: Path) -> dict:
    """What the test changes in a notebook's knobs (its first cell) before the other cells
    run: less planning and fewer sweep members, the same code. The sweep's three members are
    the README's sweep, compiled once for both; the quickstart writes under ``tmp_path``, so
    every run builds its dataset afresh."""
    return {
        "planner_benchmark.ipynb": dict(S=2, ITERS=1000),
        "quickstart.ipynb": dict(SEEDS=2, ITERATIONS=500, OUT=tmp_path,
                                 DATA_DIR=tmp_path / "data_tiny"),
        "sweep.ipynb": dict(SEEDS=1, STEPS=5),
    }.get(name, {})


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path, monkeypatch, tmp_path):
    cells = json.loads(path.read_text())["cells"]
    code = ["".join(c["source"]) for c in cells if c["cell_type"] == "code"]
    assert code, f"{path.name} has no code cells"
    monkeypatch.chdir(path.parent)
    scope = {"__name__": "__notebook__"}
    knobs = _knobs(path.name, tmp_path)
    for i, src in enumerate(code):
        try:
            exec(compile(src, f"{path.name}[cell {i}]", "exec"), scope)
        except Exception as e:  # name the cell that broke
            raise AssertionError(f"{path.name}: code cell {i} failed: {e!r}") from e
        if i == 0 and knobs:
            missing = sorted(set(knobs) - set(scope))
            assert not missing, f"{path.name}: its first cell no longer sets {missing}"
            scope.update(knobs)
    import matplotlib.pyplot as plt

    plt.close("all")
    assert os.getcwd() == str(path.parent)
