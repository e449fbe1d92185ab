"""experiments/RESULTS.md and its pages show the numbers the scripts wrote to
experiments/results/*.json."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rgm_jax.evaluate import report as eval_report

ROOT = Path(__file__).resolve().parents[1]
RES = ROOT / "experiments" / "results"
MD = (ROOT / "experiments" / "RESULTS.md").read_text()


def _make_results():
    """experiments/make_results.py as a module (it is a script, not part of the package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("mr", ROOT / "experiments" / "make_results.py")
    mr = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mr)
    return mr


def _page(name: str) -> str:
    """The page make_results wrote for one section."""
    return (RES / "sections" / f"{name}.md").read_text()


def _headline(mr, name: str) -> str:
    """RESULTS.md's text of one headline section, from its heading to the next."""
    title = next(s.title for s in mr.SECTIONS if s.name == name)
    return MD.split(f"\n## {title}\n", 1)[1].split("\n## ", 1)[0]


def test_every_result_is_shown_or_marked_not_run():
    """Every section's page has its command and its script's table, or says it has not run."""
    mr = _make_results()
    for s in mr.SECTIONS:
        body = _page(s.name)
        assert f"`{s.command}`" in body, s.name
        if (RES / s.table).exists():
            assert "Not run yet." not in body, s.name
            assert (RES / s.table).read_text().strip().splitlines()[-1] in body, s.name
        else:
            assert "Not run yet." in body, s.name


def test_results_md_opens_with_the_headlines():
    mr = _make_results()
    titles = {s.name: s.title for s in mr.SECTIONS}
    heads = [ln[3:] for ln in MD.splitlines() if ln.startswith("## ")]
    assert heads[: len(mr.HEADLINES)] == [titles[n] for n in mr.HEADLINES]
    for s in mr.SECTIONS:
        if s.name in mr.HEADLINES and (RES / s.table).exists():
            assert (RES / s.table).read_text().strip().splitlines()[-1] in _headline(mr, s.name)


def test_the_index_links_every_section_page():
    """A line in RESULTS.md's index for every section, in order, linking its page; a page for
    every section and no other; every relative link of RESULTS.md and the pages resolves."""
    mr = _make_results()
    assert len({s.name for s in mr.SECTIONS}) == len(mr.SECTIONS)
    index = MD.split("\n## Every experiment\n", 1)[1].split("\n## ", 1)[0]
    lines = re.findall(r"^- \[(.+)\]\((results/sections/[^)]+)\): \S", index, flags=re.M)
    assert lines == [(s.title, f"results/sections/{s.name}.md") for s in mr.SECTIONS]
    pages = sorted((RES / "sections").glob("*.md"))
    assert [p.stem for p in pages] == sorted(s.name for s in mr.SECTIONS)
    for md in [ROOT / "experiments" / "RESULTS.md", *pages]:
        for target in re.findall(r"\]\(([^)#\s]+)\)", md.read_text()):
            assert (md.parent / target).exists(), f"{md.name}: {target} does not exist"


def test_results_md_and_its_pages_are_what_make_results_writes():
    """Committed as generated: a table rerun without ``python experiments/make_results.py``
    would leave RESULTS.md and its pages showing the old one."""
    mr = _make_results()
    assert MD == mr.results_md()
    for s in mr.SECTIONS:
        assert _page(s.name) == mr.page(s), s.name


def test_eval_speedups_and_safety_in_results_md():
    if not (RES / "eval.json").exists():
        assert "eval.md" not in [p.name for p in RES.iterdir()]
        pytest.skip("experiments/results/eval.json: the evaluation has not been run")
    ev = json.loads((RES / "eval.json").read_text())
    eval_md = _headline(_make_results(), "eval")
    assert set(ev["groups"]) == {"seen", "unseen", "mpd"}
    for g, r in ev["groups"].items():
        row = next(ln for ln in eval_md.splitlines() if ln.startswith(f"| {g} |"))
        assert (f"| {r['maps']} | {r['problems']} | {r['runs']} | "
                f"{r['heuristic']['safe']:.2f} |") in row, g
        assert eval_report.fmt_speedup(r["first_solution_speedup"]) in row, g
        assert eval_report.fmt_speedup(r["near_optimal_speedup"]) in row, g
        # the group's top-level speedups are HRRT*'s
        assert r["near_optimal_speedup"] == r["methods"]["hrrt_star"]["near_optimal_speedup"]


def test_four_map_medians_in_results_md():
    if not (RES / "four_maps.json").exists():
        assert "four_maps.md" not in [p.name for p in RES.iterdir()]
        pytest.skip("experiments/results/four_maps.json: the experiment has not been run")
    fm = json.loads((RES / "four_maps.json").read_text())
    page = _page("four_maps")
    assert len(fm["problems"]) == 4 and fm["runs"] >= 100
    for fam, r in fm["problems"].items():
        st = r["methods"]["hrrt_star"]["first_iter"]
        med = "never" if st["median"] in (None, "inf") else f"{st['median']:.0f}"
        assert any(ln.startswith(f"| {fam} |") and "| hrrt_star |" in ln and f"| {med} (" in ln
                   for ln in page.splitlines()), fam


def test_model_bench_in_results_md():
    mb = json.loads((RES / "model_bench.json").read_text())
    page = _page("model_bench")
    for name in ("tiny", "small", "paper"):
        r = mb["presets"][name]
        if "error" in r:
            assert r["error"] in page
            continue
        assert f"| {name} | {r['params']['g']:,} / " in page
        assert f"| {r['flops_per_step'] * 1e-9:.3f} |" in page


def test_readme_results_table_is_eval_json():
    mr = _make_results()
    if not mr.HEADLINE_EVAL.exists():
        pytest.skip(f"{mr.HEADLINE_EVAL}: the evaluation has not been run")
    ev = json.loads(mr.HEADLINE_EVAL.read_text())
    assert ev["checkpoint"]["path"] == "checkpoints/small"  # the shipped model's evaluation
    readme = (ROOT / "README.md").read_text()
    assert f"{mr.MARK[0]}\n{mr.readme_table(ev)}\n{mr.MARK[1]}" in readme
    # the wall-time headline: every method's time as eval.json holds it, with its n
    assert f"{mr.WALL_MARK[0]}\n{mr.readme_wall_table(ev)}\n{mr.WALL_MARK[1]}" in readme
    lattice = next(ln for ln in readme.splitlines() if ln.startswith("| lattice path"))
    t = ev["groups"]["mpd"]["wall_time"]["lattice_path"]["near_optimal"]
    assert f"{t['mean']:.0f} [{t['ci95'][0]:.0f}, {t['ci95'][1]:.0f}]" in lattice
    head = next(ln for ln in readme.splitlines() if ln.startswith("| method | seen families"))
    assert f"{ev['groups']['unseen']['problems']} problems" in head
    for g, label in mr.LABELS.items():  # and the table says what it rests on
        row = next(ln for ln in readme.splitlines() if ln.startswith(f"| {label} |"))
        r = ev["groups"][g]
        assert row.startswith(f"| {label} | {r['maps']} | {r['problems']} | {r['runs']} |")


def _gpu_check(ctx):
    """experiments/gpu_check.py --reduced in a process of its own: (exit code, stdout,
    stderr, the JSON files it wrote). LLVM unoptimised: the test reads what each part wrote,
    not how fast it ran, and unoptimised the script's programs compile faster by more than
    their few calls lose."""
    env = dict(os.environ, XLA_FLAGS=" ".join(
        filter(None, [os.environ.get("XLA_FLAGS", ""), "--xla_backend_optimization_level=0"])))
    p = ctx.popen([sys.executable, str(ROOT / "experiments" / "gpu_check.py"), "--reduced",
                   "--out", str(ctx.tmp)], env=env, stdout=subprocess.PIPE,
                  stderr=subprocess.PIPE, text=True)
    out, err = p.communicate(timeout=900)
    return p.returncode, out, err[-3000:], sorted(ctx.tmp.glob("*.json"))


@pytest.mark.slow  # a subprocess
@pytest.mark.background.with_args(_gpu_check)
def test_gpu_check_runs_in_its_reduced_mode(background):
    """experiments/gpu_check.py --reduced on this CPU: every part runs and is written."""
    rc, out, err, files = background.result(_gpu_check)
    assert rc == 0, err
    (f,) = files
    r = json.loads(f.read_text())
    md = f.with_suffix(".md").read_text()
    # the files are the last write: the report printed at the end, with the final wall time
    assert md.strip() in out and f"{r['wall_s']:.0f} s in all" in md
    assert r["wall_s"] > 0 and r["skipped"] == [] and r["reduced"]
    assert set(r["planner"]) == {"4"}
    assert r["train"]["tiny"]["samples_per_s"] > 0 and r["training"]["finite"]
    assert r["train"]["tiny"]["sweep_k"] == 2  # gpu_check.REDUCED
    forms = r["conv_forms"]["tiny"]
    # tiny ships D's folded, G's direct and direct thin convs; the reduced mode switches all
    # three in one program
    assert set(forms["step_s"]) == {"shipped", "d_conv=direct, g_conv=phases, thin_conv=taps"}
    assert all(t > 0 for t in forms["step_s"].values())
    for k, v in forms["shipped_speedup"].items():
        assert v == pytest.approx(forms["step_s"][k] / forms["step_s"]["shipped"])
    assert all(0 <= row[a]["solved"] <= 1 and row[a]["iterations_per_s"] > 0
               for row in r["planner"].values() for a in ("rrt_star", "hrrt_star"))
    assert f.with_suffix(".md").read_text().startswith("# Accelerator check: cpu")
