"""The paper's experiment at the paper's scale: four problems planned at 201 x 201, 120 runs.

The paper plans on 201 x 201 maps, shows the model the map resized to 64 x 64, and runs
HRRT* (P_h = 0.4: ``heuristic_prob`` 0.6 here) and RRT* 120 times on each of four
map-and-state pairs (bug trap, gaps, forest, maze), comparing the iterations and lengths of
the initial and the optimal path. Here, on the 201 x 201 test split of a ``paper`` dataset:

- The problems, chosen by a rule written before any run: for each of the four families, the
  first problem of the test split (in ``eval_suite.dataset_sets`` order, one problem a map
  before a second) whose exact optimal cost is at least half the map's side, so that the
  heuristic has work to do (``four_maps.pick``, the 64 x 64 experiment's rule).
- The methods, the same ``--runs`` seeds for each: RRT*; Informed RRT*; for every
  ``--checkpoint``, HRRT* with the model's heuristic (the map coarsened to its input with
  ``encodings.model_maps``, its output resized back by the planner) at the paper's P_h and at
  ``--heuristic-prob`` (the value chosen on validation); HRRT* with the near-optimal corridor
  computed at 201 (``geometry.corridor``); HRRT* with the dataset's ground truth, the same
  corridor at 64 x 64 resized back (the oracle after the round trip the model's output makes).
- Every run makes the whole budget (``--iterations``), so the final length is known. The
  planner's step and goal radius are the 64 x 64 evaluation's scaled by 201 / 64.
- The paper's measures per run: iterations and length of the initial path; the iteration of
  "the optimal path", which the paper does not define: here the first within 1 % of the exact
  optimum (``hit_1.01``), and the length at the budget; and the first within 5 %.

The statistic and the rule, fixed before the run: per map and measure, each method's median
over its runs with a 95 % bootstrap interval (runs resampled; a run that never got there
counts at the budget, which can only flatter RRT*), and the ratio of RRT*'s median over the
method's with its interval (runs resampled together: the seeds are shared). HRRT* (the
paper's P_h) "finds its initial path in fewer iterations" on a map where that interval for
the initial path's iterations lies above 1, "with a shorter length" where the interval of
the initial length's ratio lies above 1 (RRT*'s median length over HRRT*'s), "converges
sooner" where the intervals for 5 % and 1 % lie above 1; an interval below 1 is the
opposite, one across 1 is not shown. Writes ``--out``/paper_experiment.{json,md},
paper_experiment_maps.png and paper_experiment_box.png.

    python experiments/paper_experiment.py --data data/paper_corridor \\
        --checkpoint small=checkpoints/small --iterations 10000
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import hashlib
import time
from pathlib import Path

from rgm_jax.machine import split_cpu_into_devices

split_cpu_into_devices()  # before jax loads: plan_batch shards the problems over every core

import jax  # noqa: E402
import numpy as np  # noqa: E402

from rgm_jax import evaluate, machine, viz  # noqa: E402
from rgm_jax.evaluate import suite as eval_suite  # noqa: E402
from rgm_jax.evaluate.results import Runs  # noqa: E402
from rgm_jax.io_utils import to_json, write_json_atomic, write_npz_atomic, write_text_atomic  # noqa: E402
from rgm_jax.train import checkpoint  # noqa: E402

FAMILIES = ("bugtrap", "gaps", "forest", "maze")
PAPER_PROB = 0.6  # the paper's P_h = 0.4 is the probability of a uniform sample
# (name in the JSON, what it is)
MEASURES = (("first_iter", "initial path: iterations"), ("first_cost", "initial path: length"),
            ("hit_1.05", "within 5 %: iterations"), ("hit_1.01", "optimal (1 %): iterations"),
            ("final_cost", "length at the budget"))
N_BOOT = 2000


def pick(s) -> int:
    """The rule (module docstring): the first problem whose optimum is half the side."""
    opt = evaluate.optimal_costs(s.occ, s.start, s.goal)
    ok = np.flatnonzero(opt >= 0.5 * s.occ.shape[-1])
    return int(ok[0]) if len(ok) else int(np.argmax(opt))


def raw(r, name: str) -> np.ndarray:
    """``[S, B]`` of one measure (inf: never reached, or no path)."""
    return np.asarray({"first_iter": r.first_iter, "first_cost": r.first_cost,
                       "hit_1.05": r.near_optimal, "hit_1.01": r.hit_at(1.01),
                       "final_cost": r.final_cost}[name], np.float64)


def measure(r, name: str, budget: int) -> np.ndarray:
    """``raw`` with never-reached iterations at the budget (censored); lengths as they are."""
    x = raw(r, name)
    return np.minimum(x, budget) if name.startswith(("first_iter", "hit")) else x


def median_ci(x_S: np.ndarray, rng) -> dict:
    idx = rng.integers(0, len(x_S), (N_BOOT, len(x_S)))
    boot = np.median(x_S[idx], axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5], method="nearest")
    return dict(median=float(np.median(x_S)), ci95=[float(lo), float(hi)])


def ratio_ci(base_S: np.ndarray, new_S: np.ndarray, rng) -> dict:
    """RRT*'s median over the method's, runs resampled together (shared seeds)."""
    idx = rng.integers(0, len(base_S), (N_BOOT, len(base_S)))
    with np.errstate(invalid="ignore"):  # inf over inf (no path either way): nan
        boot = np.median(base_S[idx], axis=1) / np.median(new_S[idx], axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5], method="nearest")
    with np.errstate(invalid="ignore"):
        ratio = float(np.median(base_S) / np.median(new_S))
    return dict(ratio=ratio, ci95=[float(lo), float(hi)])


def cached_runs(folder: Path, label: str, inputs: tuple, run) -> Runs:
    """``run()``'s ``Runs``, kept in ``folder`` under a hash of everything that fixes them (the
    problems, the heuristic's bytes, the algorithm, the config, the key's seed): a rerun with
    another model, or after a kill, plans only the rows it has not planned."""
    h = hashlib.sha256(repr(inputs[-2:]).encode())
    for x in inputs[:-2]:
        h.update(b"-" if x is None else np.ascontiguousarray(x).tobytes())
    path = folder / f"{h.hexdigest()[:16]}.npz"
    if path.exists():
        with np.load(path) as z:
            print(f"{label}: from {path}", flush=True)
            return Runs(**{k: z[k] for k in z.files if k != "target_ratios"},
                        target_ratios=tuple(z["target_ratios"].tolist()))
    t = time.perf_counter()
    r = run()
    print(f"{label}: {time.perf_counter() - t:.0f} s", flush=True)
    folder.mkdir(parents=True, exist_ok=True)
    arrays = {k: getattr(r, k) for k in ("first_iter", "first_cost", "final_cost", "success",
                                          "hit", "iter_s", "cost_curve", "iters_run")}
    write_npz_atomic(path, dict(arrays, target_ratios=np.asarray(r.target_ratios)))
    return r


def verdict(ci) -> str:
    return "yes" if ci[0] > 1 else "no (the opposite)" if ci[1] < 1 else "not shown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a dataset planned at 201 (preset paper)")
    ap.add_argument("--checkpoint", action="append", required=True,
                    help="NAME=DIR[@STEP], once per model")
    ap.add_argument("--runs", type=int, default=120)
    ap.add_argument("--iterations", type=int, default=10000)
    ap.add_argument("--heuristic-prob", type=float, default=evaluate.EvalConfig.heuristic_prob,
                    help="the value chosen on validation (beside the paper's 0.6)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("experiments/results/paper_scale"))
    ap.add_argument("--families", default=",".join(FAMILIES),
                    help="a subset of the four problems (e.g. one rerun at a larger budget); "
                         "the runs' seeds are split over the problems planned together, so a "
                         "subset draws other runs than the four-problem experiment: an "
                         "independent sample")
    ap.add_argument("--rrt-budget", type=int,
                    help="instead: RRT* alone on the four problems up to this budget, runs "
                         "stopping within 5 %%, and its success at 5 %% by each eighth of it "
                         "(is --iterations enough?); writes OUT/paper_experiment_budget.md")
    a = ap.parse_args()

    t0 = time.perf_counter()
    sets = eval_suite.dataset_sets(a.data, 32, "test")
    fams = tuple(a.families.split(","))
    if not set(fams) <= set(FAMILIES):
        raise SystemExit(f"--families {a.families}: a subset of {','.join(FAMILIES)}")
    chosen = {f: pick(sets[f]) for f in fams}
    take = lambda k: np.stack([getattr(sets[f], k)[chosen[f]] for f in fams])  # noqa: E731
    occ, start, goal, oracle = take("occ"), take("start"), take("goal"), take("oracle")
    side = occ.shape[-1]
    scale = side / 64  # the 64 x 64 evaluation's geometry, scaled to this grid
    base = evaluate.EvalConfig(seeds=a.runs, iterations=a.iterations, seed=a.seed,
                               ompl_problems=0, stop_at_target=None,
                               step=evaluate.EvalConfig.step * scale,
                               goal_radius=evaluate.EvalConfig.goal_radius * scale,
                               heuristic_prob=a.heuristic_prob)
    opt = evaluate.optimal_costs(occ, start, goal)
    if a.rrt_budget:
        return rrt_budget(a, base, occ, start, goal, opt, fams)
    corridor, corridor_s = evaluate.corridors(occ, start, goal, base.corridor_eps)
    k_pred, k_plan = jax.random.split(jax.random.key(a.seed))
    # (row name, algorithm, heuristic, heuristic_prob)
    rows = [("RRT*", "rrt_star", None, None), ("Informed RRT*", "informed_rrt_star", None, None)]
    heuristics = {}
    for spec in a.checkpoint:
        name, _, path = spec.partition("=")
        state, meta = checkpoint.load_spec(path)
        h = evaluate.model_heuristic(state, occ, start, goal, k_pred,
                                      checkpoint.disk_radius(meta))[-1]
        heuristics[name] = dict(path=path, step=meta["step"], h=h)
        rows += [(f"HRRT* {name} P_h 0.4", "hrrt_star", h, PAPER_PROB)]
        if a.heuristic_prob != PAPER_PROB:
            rows += [(f"HRRT* {name} {a.heuristic_prob:g}", "hrrt_star", h, a.heuristic_prob)]
    rows += [("HRRT* corridor at 201", "hrrt_star", corridor, PAPER_PROB),
             ("HRRT* oracle at 64", "hrrt_star", oracle, PAPER_PROB)]
    runs = {}
    for label, alg, h, p in rows:
        # a method that samples no heuristic is planned (and cached) at one heuristic_prob
        p = evaluate.EvalConfig.heuristic_prob if p is None else p
        cfg = dataclasses.replace(base, heuristic_prob=p)
        runs[label] = cached_runs(a.out / "runs", label, (occ, start, goal, h, opt, alg, cfg),
                                  lambda c=cfg, al=alg, hh=h: evaluate.planning_runs(
                                      occ, start, goal, hh, opt, al, c, k_plan))

    rng = np.random.default_rng(a.seed)
    problems = {}
    for b, fam in enumerate(fams):
        out = {}
        for label in runs:
            m = {n: measure(runs[label], n, a.iterations)[:, b] for n, _ in MEASURES}
            out[label] = {n: median_ci(v, rng) for n, v in m.items()}
            out[label]["reached"] = {n: float(np.isfinite(raw(runs[label], n)[:, b]).mean())
                                     for n, _ in MEASURES}
            if label != "RRT*":
                base_m = {n: measure(runs["RRT*"], n, a.iterations)[:, b] for n, _ in MEASURES}
                out[label]["vs_rrt_star"] = {n: ratio_ci(base_m[n], m[n], rng)
                                             for n, _ in MEASURES}
        problems[fam] = dict(index=chosen[fam], seen=sets[fam].group == "seen",
                             start=start[b].tolist(), goal=goal[b].tolist(),
                             optimal_cost=float(opt[b]), corridor_ms=float(corridor_s[b] * 1e3),
                             methods=out)
    claims = {}
    for name in heuristics:
        lab = f"HRRT* {name} P_h 0.4"
        claims[lab] = {fam: {q: verdict(problems[fam]["methods"][lab]["vs_rrt_star"][n]["ci95"])
                             for q, n in (("fewer initial iterations", "first_iter"),
                                          ("shorter initial path", "first_cost"),
                                          ("sooner within 5 %", "hit_1.05"),
                                          ("sooner within 1 %", "hit_1.01"))}
                       for fam in fams}
    summ = to_json(dict(
        date=datetime.datetime.now().isoformat(timespec="seconds"), machine=machine.describe(),
        data=a.data, split="test", side=side, runs=a.runs, iterations=a.iterations,
        step=base.step, goal_radius=base.goal_radius, heuristic_prob=a.heuristic_prob,
        paper_heuristic_prob=PAPER_PROB,
        checkpoints={n: dict(path=v["path"], step=v["step"]) for n, v in heuristics.items()},
        problems=problems, claims=claims, wall_s=time.perf_counter() - t0))
    a.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(a.out / "paper_experiment.json", summ)
    write_text_atomic(a.out / "paper_experiment.md", markdown(summ))
    hs = {n: v["h"] for n, v in heuristics.items()} | {"corridor at 201": corridor,
                                                       "oracle at 64": oracle}
    viz.save_heuristic_grid(a.out / "paper_experiment_maps.png", occ, start, goal, hs,
                            fams)
    viz.save_measure_boxes(a.out / "paper_experiment_box.png",
                           {lab: {n: measure(r, n, a.iterations) for n, _ in MEASURES}
                            for lab, r in runs.items()}, fams, dict(MEASURES),
                           a.iterations)
    print(markdown(summ))


def rrt_budget(a, base, occ, start, goal, opt, fams) -> None:
    cfg = dataclasses.replace(base, iterations=a.rrt_budget, stop_at_target=1.05)
    r = evaluate.planning_runs(occ, start, goal, None, opt, "rrt_star", cfg,
                               jax.random.split(jax.random.key(a.seed))[1])
    budgets = [a.rrt_budget * k // 8 for k in range(1, 9)]
    lines = ["# RRT*'s success at 5 % on the four problems against the budget", "",
             f"{a.runs} runs a problem (the experiment's seeds), runs stopping within 5 %; "
             f"success at budget b = share of runs within 5 % of the optimum by iteration b. "
             f"Step {cfg.step:.2f}, goal radius {cfg.goal_radius:.2f}.", "",
             "| problem | " + " | ".join(str(b) for b in budgets) + " |",
             "| --- | " + " | ".join("---" for _ in budgets) + " |"]
    for b, fam in enumerate(fams):
        hit = r.near_optimal[:, b]
        lines.append(f"| {fam} | " + " | ".join(f"{np.mean(hit <= x):.2f}" for x in budgets)
                     + " |")
    write_text_atomic(a.out / "paper_experiment_budget.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


def markdown(summ: dict) -> str:
    def f(v, fmt):  # JSON has inf as "inf" and nan (inf over inf) as None
        return "never" if v == "inf" else "n/a" if v is None else fmt.format(v)

    def cell(s, fmt="{:.0f}"):
        return f"{f(s['median'], fmt)} [{f(s['ci95'][0], fmt)}, {f(s['ci95'][1], fmt)}]"

    def rat(s):
        return f"{f(s['ratio'], '{:.2f}')}x [{f(s['ci95'][0], '{:.2f}')}, " \
               f"{f(s['ci95'][1], '{:.2f}')}]"

    lines = [
        "# The paper's experiment at 201 x 201", "",
        f"Test split of `{summ['data']}`, {summ['side']} x {summ['side']} maps; "
        f"{summ['runs']} runs of every method on each of {len(summ['problems'])} problems (n = "
        f"{len(summ['problems'])} problems, "
        f"{summ['runs']} runs each, the same seeds for every method), every run "
        f"{summ['iterations']} iterations; step {summ['step']:.2f} cells, goal radius "
        f"{summ['goal_radius']:.2f} (the 64 x 64 evaluation's, scaled). Medians over runs "
        "[95 % bootstrap interval]; iterations never reached count at the budget (censored: "
        "`reached` says how often they were). Models: " + ", ".join(
            f"`{n}` = `{v['path']}` step {v['step']}" for n, v in summ["checkpoints"].items())
        + ". Rule and statistic: the script's docstring, fixed before the run.", ""]
    for fam, p in summ["problems"].items():
        lines += [f"## {fam} ({'seen' if p['seen'] else 'unseen'} family), test problem "
                  f"{p['index']}, optimum {p['optimal_cost']:.1f}", "",
                  "| method | initial: iterations | initial: length | within 5 %: iterations "
                  "| within 1 %: iterations | length at the budget | reached 5 % / 1 % | "
                  "RRT* / method: initial its, initial length, 5 %, 1 % |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for lab, m in p["methods"].items():
            vs = m.get("vs_rrt_star")
            lines.append(
                f"| {lab} | {cell(m['first_iter'])} | {cell(m['first_cost'], '{:.1f}')} | "
                f"{cell(m['hit_1.05'])} | {cell(m['hit_1.01'])} | "
                f"{cell(m['final_cost'], '{:.1f}')} | {m['reached']['hit_1.05']:.2f} / "
                f"{m['reached']['hit_1.01']:.2f} | "
                + ("" if vs is None else ", ".join(rat(vs[n]) for n in
                                                    ("first_iter", "first_cost", "hit_1.05",
                                                     "hit_1.01"))) + " |")
        lines.append("")
    lines += ["## The paper's claims, per map (HRRT* at the paper's P_h against RRT*)", "",
              "| model | map | fewer initial iterations | shorter initial path | sooner within "
              "5 % | sooner within 1 % |", "| --- | --- | --- | --- | --- | --- |"]
    for lab, fams in summ["claims"].items():
        for fam, c in fams.items():
            lines.append(f"| {lab} | {fam} | " + " | ".join(c.values()) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
