"""How should HRRT* sample the heuristic: how often, and from which distribution?

On ``--per-family`` problems of every family of the dataset's ``--split`` (val: this is a
choice), HRRT* with a checkpoint's heuristic at each ``heuristic_prob`` (the probability of a
heuristic sample; the paper's P_h = 1 - heuristic_prob), against RRT* on the same seeds: the
median speedups (iterations to the first solution, to within 5 % of the optimum) over all
problems and the share of runs that reach each target at the budget. The rows of ``--probs``
sample cells in proportion to h (the paper); one more row per ``--modes`` x ``--mode-probs``
samples with another ``PlannerConfig.heuristic_mode``: ``free`` (h on free cells only: the
planner has the map, so no heuristic sample need land in an obstacle) or ``threshold``
(uniform over the free cells with h > 0.5). Writes results/{--name}.{json,md}, with the
row ``choose`` picks.

    python experiments/heuristic_prob.py --data data/small_v2_corridor --split val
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
from rgm_jax.evaluate import report as eval_report  # noqa: E402
from rgm_jax.evaluate import suite as eval_suite  # noqa: E402
from rgm_jax.evaluate.results import ProblemSet  # noqa: E402
from rgm_jax.io_utils import to_json, write_json_atomic, write_text_atomic  # noqa: E402
from rgm_jax.train import checkpoint  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="checkpoints/small", help="DIR or DIR@STEP")
    ap.add_argument("--data", required=True)
    ap.add_argument("--per-family", type=int, default=12)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--split", default="val", choices=("val", "test"),
                    help="a choice: made on val (default)")
    ap.add_argument("--iterations", type=int, default=evaluate.EvalConfig.iterations)
    ap.add_argument("--probs", default="0.2,0.4,0.6,0.8,0.95")
    ap.add_argument("--modes", default="free,threshold",
                    help="heuristic modes besides 'proportional' ('' for none)")
    ap.add_argument("--mode-probs", default="0.6,0.95",
                    help="the heuristic_prob values the other modes run at")
    ap.add_argument("--out", default="experiments/results")
    ap.add_argument("--step", type=float, default=evaluate.EvalConfig.step,
                    help="the planner's step in cells (scale it with the map: 9.42 at 201)")
    ap.add_argument("--goal-radius", type=float, default=evaluate.EvalConfig.goal_radius)
    ap.add_argument("--name", default="heuristic_prob", help="writes results/NAME.{json,md}")
    a = ap.parse_args()

    state, meta = checkpoint.load_spec(a.checkpoint)
    sets = eval_suite.dataset_sets(a.data, a.per_family, a.split)
    cat = lambda k: np.concatenate([getattr(s, k) for s in sets.values()])  # noqa: E731
    occ, start, goal = cat("occ"), cat("start"), cat("goal")
    cfg = evaluate.EvalConfig(seeds=a.seeds, iterations=a.iterations, ompl_problems=0,
                              step=a.step, goal_radius=a.goal_radius)
    key = jax.random.key(0)
    # The model's heuristic once (the sweep changes only the planner), and the optimum.
    res = evaluate.evaluate_problems(state, ProblemSet(occ=occ, start=start, goal=goal), key,
                                     cfg=cfg, methods=("rrt_star",),
                                     disk_radius=checkpoint.disk_radius(meta))
    base, h, opt = res.runs["rrt_star"], res.heuristic, res.opt_cost
    k_plan = jax.random.split(key)[1]  # the key evaluate_problems planned RRT* with
    runs = [(f"{float(x):g}", float(x), "proportional") for x in a.probs.split(",")]
    runs += [(f"{float(x):g} {mode}", float(x), mode) for mode in a.modes.split(",") if mode
             for x in a.mode_probs.split(",")]
    rows = {}
    for name, p, mode in runs:
        r = evaluate.planning_runs(occ, start, goal, h, opt, "hrrt_star",
                                   dataclasses.replace(cfg, heuristic_prob=p,
                                                       heuristic_mode=mode), k_plan)
        rows[name] = dict(
            first_solution_speedup=evaluate.speedup(base.first_iter, r.first_iter, key,
                                                    cfg.iterations, map_id_B=res.map_id),
            near_optimal_speedup=evaluate.speedup(base.near_optimal, r.near_optimal, key,
                                                  cfg.iterations, map_id_B=res.map_id),
            within_5pct=float(np.isfinite(r.near_optimal).mean()),
        )
        print(name, rows[name])
    summ = to_json(dict(problems=int(len(occ)), seeds=a.seeds, split=a.split, data=str(a.data),
                        checkpoint=str(a.checkpoint),
                        iterations=a.iterations, checkpoint_step=meta["step"],
                        step=a.step, goal_radius=a.goal_radius,
                        rrt_star_within_5pct=float(np.isfinite(base.near_optimal).mean()),
                        sweep=rows))
    out = Path(a.out)
    write_json_atomic(out / f"{a.name}.json", summ)
    write_text_atomic(out / f"{a.name}.md", markdown(summ))


# The rule, set when the first validation sweep showed that a higher heuristic_prob buys
# larger median speedups with fewer runs reaching their target: keep first-path success
# within this much of RRT*'s (a heuristic that makes planning fail is a regression).
FIRST_PATH_TOL = 0.02


def choose(summ: dict, tol: float = FIRST_PATH_TOL) -> str:
    """Of the rows whose first-path success at the budget is at most ``tol`` below RRT*'s,
    the one with the largest median speedup to within 5 % (with proportional sampling alone
    that is the largest such heuristic_prob: the speedup grows with it)."""
    ok = [(r["near_optimal_speedup"]["median"] or 0.0, p) for p, r in summ["sweep"].items()
          if r["first_solution_speedup"]["success_new"]
          >= r["first_solution_speedup"]["success_base"] - tol]
    return max(ok)[1] if ok else "none"


def markdown(summ: dict) -> str:
    sw = summ["sweep"]
    base = next(iter(sw.values()))["first_solution_speedup"]["success_base"]
    md = [f"{summ['problems']} {summ.get('split', 'test')} problems (every family), "
          f"{summ['seeds']} seeds, {summ['iterations']} iterations. RRT*'s success at the "
          f"budget: first path {base:.1%}, within 5 % {summ['rrt_star_within_5pct']:.1%}. "
          f"Checkpoint `{summ.get('checkpoint', 'checkpoints/small')}`. "
          f"Chosen: **{choose(summ)}**, the fastest to within 5 % (median) of the rows whose "
          f"first-path success stays within {FIRST_PATH_TOL * 100:.0f} points of RRT*'s.", "",
          "| heuristic_prob | first-solution speedup | within-5 % speedup | success first | "
          "success 5 % |", "| --- | --- | --- | --- | --- |"]
    for p, r in sw.items():
        md.append(f"| {p} | {eval_report.fmt_speedup(r['first_solution_speedup'])} | "
                  f"{eval_report.fmt_speedup(r['near_optimal_speedup'])} | "
                  f"{r['first_solution_speedup']['success_new']:.1%} | "
                  f"{r['near_optimal_speedup']['success_new']:.1%} |")
    return "\n".join(md) + "\n"


if __name__ == "__main__":
    main()
