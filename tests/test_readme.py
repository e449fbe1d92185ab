"""The README's Python snippets run as written (on a stand-in for the tiny dataset)."""

import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def test_readme_python_snippets_run(tmp_path, monkeypatch, fake_dataset):
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert len(blocks) == 3, "train_step, sweep and planner snippets"
    data_dir = fake_dataset(tmp_path)
    scope = {}
    for i, src in enumerate(blocks):
        src = src.replace('"data/tiny"', repr(str(data_dir)))
        exec(compile(src, f"README.md python block {i}", "exec"), scope)
    assert scope["h_TxBxSxSx1"].shape == (2, 4, 32, 32, 1)  # tiny: T = 2, batch 4, 32 x 32
    assert np.asarray(scope["metrics"]["g_loss"]).shape == (3,)  # one loss per sweep member
    res = scope["res"]
    assert res.cost.shape == (16, 4) and bool(np.all(res.success))
    assert bool(np.all(np.asarray(res.cost) >= 69.19 - 1e-2))  # never below the exact optimum
