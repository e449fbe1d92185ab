"""What can a perfect heuristic buy under HRRT*'s sampling rule? The oracle and the corridor.

On ``--per-family`` problems of every family of the dataset's ``--split`` (val: the ceiling
informs choices, so it is measured where choices are made), HRRT* samples the oracle (the
dataset's ground truth, given: no time counted) and the near-optimal corridor computed from
the problem on the spot (its time counted, one core) at every ``--probs`` value of
``heuristic_prob``, against RRT* on the same seeds. Per row: the speedups over RRT* (median of
ratios and ratio of means of restricted mean iterations, to a first path and to within 5 %),
success at the budget, the corridor's wall milliseconds to within 5 % and its time speedup,
and the oracle's 5 % speedup per family. Where the corridor equals the oracle cell for cell
(a corridor dataset at the planning resolution) its runs are the oracle's, bit for bit (the
same heuristic and keys), and are reused.

The statistic, fixed before the run: the ceiling is the largest median speedup to within 5 %
over the rows whose success at 5 % is no more than 2 points below RRT*'s (a heuristic that
makes planning fail is no gain). Writes results/{--name}.{json,md}.

    python experiments/ceiling.py --data data/small_v2_corridor --split val
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from rgm_jax.machine import split_cpu_into_devices

split_cpu_into_devices()  # before jax loads: plan_batch shards the problems over every core

import jax  # noqa: E402
import numpy as np  # noqa: E402

from rgm_jax import evaluate  # noqa: E402
from rgm_jax.evaluate import stats  # noqa: E402
from rgm_jax.evaluate import suite as eval_suite  # noqa: E402
from rgm_jax.evaluate.results import SetResult  # noqa: E402
from rgm_jax.io_utils import to_json, write_json_atomic, write_text_atomic  # noqa: E402

SUCCESS_TOL = 0.02  # the rule above: success at 5 % at most this far below RRT*'s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="val", choices=("val", "test"))
    ap.add_argument("--per-family", type=int, default=16)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--iterations", type=int, default=evaluate.EvalConfig.iterations)
    ap.add_argument("--probs", default="0.3,0.45,0.6,0.8,0.95")
    ap.add_argument("--out", default="experiments/results")
    ap.add_argument("--name", default="ceiling", help="writes results/NAME.{json,md}")
    a = ap.parse_args()

    sets = eval_suite.dataset_sets(a.data, a.per_family, a.split)
    cat = lambda k: np.concatenate([getattr(s, k) for s in sets.values()])  # noqa: E731
    occ, start, goal, oracle = cat("occ"), cat("start"), cat("goal"), cat("oracle")
    family = np.concatenate([[n] * len(s) for n, s in sets.items()])
    cfg = evaluate.EvalConfig(seeds=a.seeds, iterations=a.iterations, ompl_problems=0)
    key = jax.random.key(0)
    opt = evaluate.optimal_costs(occ, start, goal)
    corr, corr_s = evaluate.corridors(occ, start, goal, cfg.corridor_eps)
    same = corr.shape == oracle.shape and bool(np.array_equal(corr, oracle))
    base = evaluate.planning_runs(occ, start, goal, None, opt, "rrt_star", cfg, key)
    map_id = evaluate.map_ids(occ)
    T = cfg.iterations
    rows = {}
    for p in (float(x) for x in a.probs.split(",")):
        c = dataclasses.replace(cfg, heuristic_prob=p)
        orc = evaluate.planning_runs(occ, start, goal, oracle, opt, "hrrt_star", c, key)
        cor = orc if same else evaluate.planning_runs(occ, start, goal, corr, opt,
                                                      "hrrt_star", c, key)
        res = SetResult(scores=None, opt_cost=opt, map_id=map_id, corridor_s=corr_s,
                        runs={"rrt_star": base, "hrrt_star_oracle": orc,
                              "hrrt_star_corridor": cor})
        wall = evaluate.wall_time(res, key, c)["wall_time"]
        def sp(b, n, sel=slice(None)):
            return evaluate.speedup(b[:, sel], n[:, sel], key, T, map_id_B=map_id[sel],
                                    n_boot=cfg.n_boot)

        row = {}
        for m, r in (("oracle", orc), ("corridor", cor)):
            row[m] = dict(first_solution_speedup=sp(base.first_iter, r.first_iter),
                          near_optimal_speedup=sp(base.near_optimal, r.near_optimal),
                          wall_time=wall[f"hrrt_star_{m}"])
        row["oracle_by_family"] = {
            f: sp(base.near_optimal, orc.near_optimal, family == f) for f in sets}
        rows[f"{p:g}"] = row
        print(p, {m: row[m]["near_optimal_speedup"].median for m in ("oracle", "corridor")})
    summ = to_json(dict(
        problems=int(len(occ)), maps=int(len(np.unique(map_id))), seeds=a.seeds,
        split=a.split, data=str(a.data), iterations=T, corridor_eps=cfg.corridor_eps,
        corridor_equals_oracle=same, corridor_ms=float(np.mean(corr_s) * 1e3),
        rrt_star_success=dict(first=stats.success(base.first_iter, T),
                              near_optimal=stats.success(base.near_optimal, T)),
        rrt_star_wall_time=wall["rrt_star"], sweep=rows))
    out = Path(a.out)
    write_json_atomic(out / f"{a.name}.json", summ)
    write_text_atomic(out / f"{a.name}.md", markdown(summ))


def ceiling(summ: dict, method: str = "oracle", tol: float = SUCCESS_TOL):
    """(heuristic_prob, median 5 % speedup) of the row the rule picks, or None."""
    ok = summ["rrt_star_success"]["near_optimal"] - tol
    rows = [(r[method]["near_optimal_speedup"]["median"], p) for p, r in summ["sweep"].items()
            if r[method]["near_optimal_speedup"]["success_new"] >= ok]
    return max(rows)[::-1] if rows else None


def markdown(summ: dict) -> str:
    f = eval_suite
    succ = summ["rrt_star_success"]
    pick = ceiling(summ)
    same = ("The corridor equals the oracle cell for cell on these problems, so its runs are "
            "the oracle's (the same heuristic and keys); only its time differs."
            if summ["corridor_equals_oracle"] else
            "The corridor differs from the oracle on these problems: its runs are its own.")
    md = [f"{summ['problems']} {summ['split']} problems on {summ['maps']} maps (every family), "
          f"{summ['seeds']} seeds each, a budget of {summ['iterations']} iterations; RRT*'s "
          f"success at the budget: first path {succ['first']:.1%}, within 5 % "
          f"{succ['near_optimal']:.1%}; RRT* to within 5 %: "
          f"{f.fmt_estimate(summ['rrt_star_wall_time']['near_optimal'])} ms a problem. "
          f"Corridor at eps {summ['corridor_eps']:g}: {summ['corridor_ms']:.1f} ms a problem "
          f"(one core). {same} Speedups over RRT*: median over problems of the ratio of "
          "restricted mean iterations [95 % two-level bootstrap], and the ratio of means. "
          f"The ceiling (rule fixed before the run: the largest median 5 % speedup whose "
          f"success at 5 % is within {SUCCESS_TOL * 100:.0f} points of RRT*'s): "
          + (f"**{pick[1]:.2f}x at heuristic_prob {pick[0]}**." if pick else "**none**."), "",
          "| heuristic_prob | oracle first | oracle 5 % | ratio of means 5 % | "
          "success first / 5 % | corridor: ms to 5 % mean [95 %] | time speedup 5 %: median "
          "/ ratio of means |", "| --- " * 7 + "|"]
    for p, r in summ["sweep"].items():
        o, c = r["oracle"], r["corridor"]
        n = o["near_optimal_speedup"]
        md.append(f"| {p} | {f.fmt_speedup(o['first_solution_speedup'])} | "
                  f"{f.fmt_speedup(n)} | {f.fmt_ratio_of_means(n)} | "
                  f"{o['first_solution_speedup']['success_new']:.1%} / "
                  f"{n['success_new']:.1%} | "
                  f"{f.fmt_estimate(c['wall_time']['near_optimal'])} | "
                  f"{f.fmt_speedup(c['wall_time']['near_optimal_speedup'])} / "
                  f"{f.fmt_ratio_of_means(c['wall_time']['near_optimal_speedup'])} |")
    fams = list(next(iter(summ["sweep"].values()))["oracle_by_family"])
    md += ["", "The oracle's median speedup to within 5 % by family (success at 5 % in "
           "brackets):", "", "| heuristic_prob | " + " | ".join(fams) + " |",
           "| --- " * (len(fams) + 1) + "|"]
    for p, r in summ["sweep"].items():
        by = r["oracle_by_family"]
        md.append(f"| {p} | " + " | ".join(
            f"{by[x]['median']:.2f} ({by[x]['success_new']:.0%})" for x in fams) + " |")
    return "\n".join(md) + "\n"


if __name__ == "__main__":
    main()
