"""The notebooks run top to bottom (their code cells, in order, in the notebook's folder), each
in a process of its own started as a background job (tests/conftest.py)."""

import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # executes the notebooks

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def _knobs(name: str, tmp: Path) -> dict:
    """What the test changes in a notebook's knobs (its first cell) before the other cells
    run: less planning and fewer sweep members, the same code. The quickstart writes under
    the job's own folder, so every run builds its dataset afresh."""
    return {
        "planner_benchmark.ipynb": dict(S=2, ITERS=1000),
        "quickstart.ipynb": dict(SEEDS=2, ITERATIONS=500, OUT=tmp, DATA_DIR=tmp / "data_tiny"),
        "sweep.ipynb": dict(SEEDS=1, STEPS=5),
    }.get(name, {})


def _knob_block(knobs: dict) -> str:
    """Source that checks the first cell set every knob, then overrides them."""
    lines = [f"_missing = sorted(set({sorted(knobs)!r}) - set(globals()))",
             "assert not _missing, f'its first cell no longer sets {_missing}'"]
    for k, v in knobs.items():
        lines.append(f"{k} = __import__('pathlib').Path({str(v)!r})" if isinstance(v, Path)
                     else f"{k} = {v!r}")
    return "\n".join(lines) + "\n"


def _job(path: Path):
    def job(ctx):
        cells = json.loads(path.read_text())["cells"]
        code = ["".join(c["source"]) for c in cells if c["cell_type"] == "code"]
        if not code:
            return f"{path.name} has no code cells"
        blocks = [(f"{path.name}[cell {i}]", src) for i, src in enumerate(code)]
        if knobs := _knobs(path.name, ctx.tmp):
            blocks.insert(1, (f"{path.name}[the test's knobs]", _knob_block(knobs)))
        # a notebook leaves the working directory where it found it
        blocks.append(("the test's check", f"import os\nassert os.getcwd() == "
                                           f"{str(path.parent)!r}, os.getcwd()\n"))
        return ctx.run_blocks(blocks, path.parent, ctx.tmp)

    job.__name__ = f"notebook_{path.stem}"
    return job


JOBS = {p.name: _job(p) for p in NOTEBOOKS}


@pytest.mark.parametrize("path", [
    pytest.param(p, id=p.name, marks=pytest.mark.background.with_args(JOBS[p.name]))
    for p in NOTEBOOKS])
def test_notebook_runs(path, background):
    err = background.result(JOBS[path.name])
    assert not err, err
