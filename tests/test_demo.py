"""``rgm-jax demo`` end to end at the tiny preset: it trains, plans, reports, and a rerun
reuses its data and run and reports the same numbers. The two runs are one background job, a
process of its own (tests/conftest.py)."""

import json

import pytest

from rgm_jax import demo
from rgm_jax.cli import main
from rgm_jax.evaluate.report import fmt_speedup

# One problem per family: every family's planning batch has the same shape, so each method's
# planner compiles once, not once per family.
CFG = demo.DemoConfig(preset="tiny", per_family=1, seeds=2, iterations=300, tree_iterations=100,
                      featured=1, train_steps=2)

# The demo, then its rerun, in the job's process: what each returned (checked there to equal
# what it wrote), and the dataset shards' modification times before the rerun.
TWO_RUNS = """
import json, pathlib
from rgm_jax import demo
from rgm_jax.demo import DemoConfig
out = pathlib.Path({out!r})
first = demo.run_demo(out, train=True, cfg={cfg!r}, progress=False)
assert first == json.loads((out / "summary.json").read_text()), "returned != summary.json"
shards = {{str(f): f.stat().st_mtime_ns for f in out.glob("demo-*/*.npz")}}
again = demo.run_demo(out, train=True, cfg={cfg!r}, progress=False)
assert again == json.loads((out / "summary.json").read_text()), "rerun: != summary.json"
after = {{str(f): f.stat().st_mtime_ns for f in out.glob("demo-*/*.npz")}}
(out.parent / "runs.json").write_text(json.dumps(dict(first=first, again=again,
                                                      shards=shards, after=after)))
"""


def _two_demos(ctx):
    out = ctx.tmp / "demo"
    err = ctx.run_blocks([("the demo and its rerun", TWO_RUNS.format(out=str(out), cfg=CFG))],
                         ctx.tmp, ctx.tmp)
    return err, out, (None if err else json.loads((ctx.tmp / "runs.json").read_text()))


@pytest.fixture(scope="module")
def demo_out(background):
    err, out, runs = background.result(_two_demos)
    assert not err, err
    return out, runs


pytestmark = pytest.mark.slow  # the whole demo, end to end
in_the_job = pytest.mark.background.with_args(_two_demos)


@in_the_job
def test_report_and_summary(demo_out):
    out, runs = demo_out
    s = runs["again"]  # the files on disk are the rerun's (equal to the first: next test)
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


@in_the_job
def test_rerun_reuses_data_and_run_and_reports_the_same(demo_out):
    _, runs = demo_out
    assert _untimed(runs["again"]) == _untimed(runs["first"])
    assert runs["shards"] and runs["shards"] == runs["after"]


# what a clock or the machine's state measured: the date, times, timing, wall time and what
# is read from it, and the machine's load average and date
_TIMED = ("date", "times", "timing", "machine", "wall_time", "learned_wins_near_optimal",
          "best_classical", "learned_vs_best_classical")


def _untimed(x):
    """The summary without what a clock or the machine's state measured (``_TIMED``)."""
    if isinstance(x, dict):
        return {k: _untimed(v) for k, v in x.items() if k not in _TIMED}
    return x


def test_cli_bad_input(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--train", "--checkpoint", "x"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path), "--checkpoint", str(tmp_path / "nope"),
                 "--per-family", "1", "--seeds", "1", "--iterations", "100",
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "nope: no checkpoint there" in err and err.count("\n") == 1
