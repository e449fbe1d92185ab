"""How often should HRRT* sample the heuristic? A sweep the paper leaves as future work.

On the first ``--per-family`` test problems of every family of the dataset, HRRT* with the
``small`` checkpoint's heuristic at each ``heuristic_prob`` (the probability of a heuristic
sample; the paper's P_h = 1 - heuristic_prob), against RRT* on the same seeds: the median
speedups (iterations to the first solution, to within 5 % of the optimum) over all problems
and the share of runs within 5 % at the budget. One more row per ``--masked`` probability:
the same heuristic with its obstacle cells zeroed (free at inference: the planner has the map),
so no heuristic sample is wasted inside an obstacle. Writes results/heuristic_prob.{json,md}.

    python experiments/heuristic_prob.py --data data/small
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from rgm_jax.distributed import split_cpu_into_devices

split_cpu_into_devices()  # before jax loads: plan_batch shards the problems over every core

import jax  # noqa: E402
import numpy as np  # noqa: E402

from rgm_jax import checkpoint, eval_suite, evaluate, ground_truth  # noqa: E402
from rgm_jax.io_utils import write_json_atomic  # noqa: E402
from rgm_jax.results import ProblemSet, to_json  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="checkpoints/small")
    ap.add_argument("--data", required=True)
    ap.add_argument("--per-family", type=int, default=12)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--split", default="val", choices=("val", "test"),
                    help="a choice: made on val (default)")
    ap.add_argument("--iterations", type=int, default=evaluate.EvalConfig.iterations)
    ap.add_argument("--probs", default="0.2,0.4,0.6,0.8,0.95")
    ap.add_argument("--masked", default="0.6,0.95", help="heuristic_prob values also run with "
                    "the heuristic masked to free cells ('' for none)")
    ap.add_argument("--out", default="experiments/results")
    a = ap.parse_args()

    state, meta = checkpoint.load(a.checkpoint)
    sets = eval_suite.dataset_sets(a.data, a.per_family, a.split)
    cat = lambda k: np.concatenate([getattr(s, k) for s in sets.values()])  # noqa: E731
    occ, start, goal = cat("occ"), cat("start"), cat("goal")
    cfg = evaluate.EvalConfig(seeds=a.seeds, iterations=a.iterations, ompl_problems=0)
    key = jax.random.key(0)
    # The model's heuristic once (the sweep changes only the planner), and the optimum.
    res = evaluate.evaluate_problems(state, ProblemSet(occ=occ, start=start, goal=goal), key,
                                     cfg=cfg, methods=("rrt_star",),
                                     disk_radius=checkpoint.disk_radius(meta))
    base, h, opt = res.runs["rrt_star"], res.heuristic, res.opt_cost
    k_plan = jax.random.split(key)[1]  # the key evaluate_problems planned RRT* with
    free = ~(ground_truth.to_model_res(occ, h.shape[-1]) > 0.5)
    runs = [(f"{float(x):g}", float(x), h) for x in a.probs.split(",")]
    runs += [(f"{float(x):g} masked", float(x), h * free) for x in a.masked.split(",") if x]
    rows = {}
    for name, p, hh in runs:
        r = evaluate.planning_runs(occ, start, goal, hh, opt, "hrrt_star",
                                   dataclasses.replace(cfg, heuristic_prob=p), k_plan)
        rows[name] = dict(
            first_solution_speedup=evaluate.speedup(base.first_iter, r.first_iter, key,
                                                    cfg.iterations, map_id_B=res.map_id),
            near_optimal_speedup=evaluate.speedup(base.near_optimal, r.near_optimal, key,
                                                  cfg.iterations, map_id_B=res.map_id),
            within_5pct=float(np.isfinite(r.near_optimal).mean()),
        )
        print(name, rows[name])
    summ = to_json(dict(problems=int(len(occ)), seeds=a.seeds, split=a.split,
                        iterations=a.iterations, checkpoint_step=meta["step"],
                        rrt_star_within_5pct=float(np.isfinite(base.near_optimal).mean()),
                        sweep=rows))
    out = Path(a.out)
    write_json_atomic(out / "heuristic_prob.json", summ)
    md = [f"{summ['problems']} {a.split} problems (every family), {a.seeds} seeds, {a.iterations} "
          f"iterations. RRT* reached 5 % of the optimum in "
          f"{summ['rrt_star_within_5pct']:.0%} of its runs.", "",
          "| heuristic_prob | first-solution speedup | within-5 % speedup | runs within 5 % |",
          "| --- | --- | --- | --- |"]
    for p, r in summ["sweep"].items():
        md.append(f"| {p} | {eval_suite.fmt_speedup(r['first_solution_speedup'])} | "
                  f"{eval_suite.fmt_speedup(r['near_optimal_speedup'])} | {r['within_5pct']:.0%} |")
    (out / "heuristic_prob.md").write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
