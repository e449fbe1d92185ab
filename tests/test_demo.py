"""``rgm-jax demo`` end to end at the tiny preset: it trains, plans, reports, and a rerun
reuses its data and run and reports the same numbers."""

import json

import pytest

from rgm_jax import demo
from rgm_jax.cli import main
from rgm_jax.eval_suite import fmt_speedup

pytestmark = pytest.mark.slow  # the whole demo, end to end

# One problem per family: every family's planning batch has the same shape, so each method's
# planner compiles once, not once per family.
CFG = demo.DemoConfig(preset="tiny", per_family=1, seeds=2, iterations=300, tree_iterations=100,
                      featured=1, train_steps=2)


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    return out, demo.run_demo(out, train=True, cfg=CFG, progress=False)


def test_report_and_summary(demo_out):
    out, s = demo_out
    assert s == json.loads((out / "summary.json").read_text())
    assert s["families"] == ["forest", "maze"] and s["step"] == 2
    assert s["problems"] == sum(r["problems"] for r in s["per_family"].values()) > 0
    assert set(s["all"]["methods"]) == set(demo.METHODS)
    for f in s["figures"]:
        assert (out / f).read_bytes()[:4] == b"\x89PNG", f
    rep = (out / "report.md").read_text()
    hr = s["all"]["methods"]["hrrt_star"]
    # the report shows the summary's numbers, not numbers of its own
    assert f"| {fmt_speedup(hr['first_solution_speedup'])} |" in rep
    assert f"IoU with the ground truth {s['all']['heuristic']['iou']:.2f}" in rep
    assert all(f"![{f}]({f})" in rep for f in s["figures"])


def test_rerun_reuses_data_and_run_and_reports_the_same(demo_out):
    out, s = demo_out
    shards = {f: f.stat().st_mtime_ns for f in out.glob("demo-*/*.npz")}
    again = demo.run_demo(out, train=True, cfg=CFG, progress=False)
    assert _untimed(again) == _untimed(s)
    assert shards and shards == {f: f.stat().st_mtime_ns for f in out.glob("demo-*/*.npz")}


def _untimed(x):
    """The summary without what a clock or the machine's state measured (the date, times,
    timing, and the machine's load average and date)."""
    if isinstance(x, dict):
        return {k: _untimed(v) for k, v in x.items()
                if k not in ("date", "times", "timing", "machine")}
    return x


def test_cli_bad_input(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--train", "--checkpoint", "x"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path), "--checkpoint", str(tmp_path / "nope"),
                 "--per-family", "1", "--seeds", "1", "--iterations", "100",
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "nope: no checkpoint there" in err and err.count("\n") == 1
