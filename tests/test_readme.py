"""The README's Python snippets run as written (on a stand-in for the tiny dataset), in a
process of their own started as a background job (tests/conftest.py)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Run after the snippets, in their namespace.
CHECKS = """
import numpy as np
assert h_TxBxSxSx1.shape == (2, 4, 32, 32, 1), h_TxBxSxSx1.shape  # tiny: T = 2, batch 4
assert np.asarray(metrics["g_loss"]).shape == (3,)  # one loss per sweep member
assert res.cost.shape == (16, 4) and bool(np.all(res.success)), res.success
assert bool(np.all(np.asarray(res.cost) >= 69.19 - 1e-2))  # never below the exact optimum
"""


def _snippets(ctx):
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    if len(blocks) != 3:
        return f"{len(blocks)} python blocks in README.md: want the train_step, sweep, planner"
    (ctx.tmp / "data").mkdir()
    data_dir = ctx.fake_dataset(ctx.tmp / "data")
    blocks = [(f"README.md python block {i}", src.replace('"data/tiny"', repr(str(data_dir))))
              for i, src in enumerate(blocks)]
    return ctx.run_blocks([*blocks, ("the test's checks", CHECKS)], ctx.tmp, ctx.tmp)


@pytest.mark.slow  # a subprocess
@pytest.mark.background.with_args(_snippets)
def test_readme_python_snippets_run(background):
    err = background.result(_snippets)
    assert not err, err
