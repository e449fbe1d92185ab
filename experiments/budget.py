"""How many iterations the evaluation needs: RRT*'s success at reaching a first path and
within 5 % of the optimum, against the budget, per family, on the VALIDATION split.

The evaluation's budget must let RRT* reach 5 % of the optimum in at least 90 % of its runs on
every family but mazes, or the speedups measure the budget more than the planners. One long
run per seed answers every smaller budget: a run's iteration to 5 % is known, so its success
at budget b is ``hit <= b``.

    python experiments/budget.py --data data/small_v2_corridor   # results/budget.{json,md}
    python experiments/budget.py --data data/paper_corridor --step 9.42 --goal-radius 4.71 \
        --iterations 20000 --budgets 4000,8000,12000,16000,20000 --name budget_201
"""

from __future__ import annotations

import argparse
import datetime
import time
from pathlib import Path

from rgm_jax.machine import split_cpu_into_devices

split_cpu_into_devices()  # before jax loads: plan_batch shards the problems over every core

import jax  # noqa: E402
import numpy as np  # noqa: E402

from rgm_jax import evaluate, machine  # noqa: E402
from rgm_jax.evaluate import stats  # noqa: E402
from rgm_jax.evaluate import suite as eval_suite  # noqa: E402
from rgm_jax.io_utils import write_json_atomic, write_text_atomic  # noqa: E402

HERE = Path(__file__).parent


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a dataset with a val split")
    ap.add_argument("--per-family", type=int, default=16)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--iterations", type=int, default=10_000)
    ap.add_argument("--budgets", default="2000,4000,6000,8000,10000")
    ap.add_argument("--step", type=float, default=evaluate.EvalConfig.step,
                    help="the planner's step in cells (scale it with the map: 3 at 64)")
    ap.add_argument("--goal-radius", type=float, default=evaluate.EvalConfig.goal_radius)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--name", default="budget", help="writes OUT/NAME.{json,md}")
    a = ap.parse_args(argv)
    budgets = [int(b) for b in a.budgets.split(",")]
    cfg = evaluate.EvalConfig(seeds=a.seeds, iterations=a.iterations, ompl_problems=0,
                              step=a.step, goal_radius=a.goal_radius)
    sets = eval_suite.dataset_sets(a.data, a.per_family, split="val")
    rows, t0 = {}, time.perf_counter()
    for i, (fam, s) in enumerate(sets.items()):
        opt = evaluate.optimal_costs(s.occ, s.start, s.goal)
        r = evaluate.planning_runs(s.occ, s.start, s.goal, None, opt, "rrt_star", cfg,
                                   jax.random.key(i))
        rows[fam] = dict(
            maps=int(len(np.unique(evaluate.map_ids(s.occ)))), problems=int(len(opt)),
            runs=int(r.first_iter.size),
            first={str(b): stats.success(r.first_iter, b) for b in budgets},
            near_optimal={str(b): stats.success(r.near_optimal, b) for b in budgets})
        print(fam, rows[fam]["near_optimal"], f"{time.perf_counter() - t0:.0f} s", flush=True)
    res = dict(date=datetime.date.today().isoformat(), split="val", data=str(a.data),
               seeds=a.seeds, iterations=a.iterations, budgets=budgets, families=rows,
               step=a.step, goal_radius=a.goal_radius,
               wall_s=time.perf_counter() - t0, machine=machine.describe())
    write_json_atomic(a.out / f"{a.name}.json", res)
    md = ["# RRT*'s success against the budget (validation split)", "",
          f"{a.seeds} seeds on each of `--per-family` {a.per_family} validation problems a "
          f"family (spread over its maps), one run of {a.iterations} iterations each; success "
          "at budget b = share of runs whose first path (or cost within 5 % of the exact "
          f"optimum) came by iteration b. Step {a.step:g} cells, goal radius "
          f"{a.goal_radius:g}.", "",
          "| family | maps | problems | runs | " + " | ".join(
              f"first / 5 % at {b}" for b in budgets) + " |",
          "| --- | --- | --- | --- | " + " | ".join("---" for _ in budgets) + " |"]
    for fam, r in rows.items():
        md.append(f"| {fam} | {r['maps']} | {r['problems']} | {r['runs']} | " + " | ".join(
            f"{r['first'][str(b)]:.2f} / {r['near_optimal'][str(b)]:.2f}" for b in budgets) + " |")
    write_text_atomic(a.out / f"{a.name}.md", "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
