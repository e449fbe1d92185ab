"""The paper's four-map experiment: RRT* against HRRT* with the learned heuristic, 120 runs each.

One test problem from each of four families (two seen in training, two not): the first whose
exact optimal path is at least half the map's side (a problem where the heuristic has work to
do). On each, ``--runs`` seeded runs of RRT*, of HRRT* (the evaluation's heuristic_prob,
``EvalConfig``) with the model's
heuristic and of HRRT* with the ground truth (the oracle), the same seeds for all three.
Per run: first-solution iteration and cost, the first iteration within 1, 5 and 10 % of the
exact optimum; a run stops within 1 % (the tightest of them), so the final cost is known only
with ``--full-runs``. Writes experiments/results/four_maps.{json,md} and the figures
four_maps.png (maps and heuristics) and four_maps_box.png (box plots, HRRT* beside RRT*).

    python experiments/four_maps.py --checkpoint checkpoints/small --data DATA_DIR
"""

from __future__ import annotations

import argparse
import datetime
from pathlib import Path

from rgm_jax.machine import split_cpu_into_devices

split_cpu_into_devices()  # before jax loads: plan_batch shards the problems over every core

import jax  # noqa: E402
import numpy as np  # noqa: E402

from rgm_jax import evaluate, machine, viz  # noqa: E402
from rgm_jax.evaluate import suite as eval_suite  # noqa: E402
from rgm_jax.evaluate.results import ProblemSet  # noqa: E402
from rgm_jax.io_utils import to_json, write_json_atomic  # noqa: E402
from rgm_jax.train import checkpoint  # noqa: E402

FAMILIES = ("bugtrap", "gaps", "forest", "maze")
# (name in four_maps.json, the runs' [S, B] array)
FIELDS = (("first_iter", lambda r: r.first_iter), ("first_cost", lambda r: r.first_cost),
          ("hit_1.01", lambda r: r.hit_at(1.01)), ("hit_1.05", lambda r: r.near_optimal),
          ("hit_1.1", lambda r: r.hit_at(1.1)), ("final_cost", lambda r: r.final_cost))
METHODS = ("rrt_star", "hrrt_star", "hrrt_star_oracle")


def pick(sets: dict, fam: str) -> int:
    s = sets[fam]
    opt = evaluate.optimal_costs(s.occ, s.start, s.goal)
    ok = np.flatnonzero(opt >= 0.5 * s.occ.shape[-1])
    return int(ok[0]) if len(ok) else int(np.argmax(opt))


def stats(x: np.ndarray) -> dict | None:
    """Median and quartiles; runs that never got there are inf and count as the largest.
    None where runs stopped before they could tell (nan: the final cost of stopped runs)."""
    if np.isnan(x).any():
        return None
    q1, med, q3 = np.percentile(x, [25, 50, 75], method="nearest")
    return dict(median=float(med), q1=float(q1), q3=float(q3),
                reached=float(np.isfinite(x).mean()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="checkpoints/small")
    ap.add_argument("--data", required=True)
    ap.add_argument("--runs", type=int, default=120)
    ap.add_argument("--iterations", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="experiments/results")
    ap.add_argument("--full-runs", action="store_true",
                    help="every run makes the whole budget, so the final cost is known "
                    "(default: a run stops within 1 %% of the optimum, the tightest target "
                    "reported, and its final cost is nan)")
    a = ap.parse_args()

    state, meta = checkpoint.load(a.checkpoint)
    sets = eval_suite.dataset_sets(a.data, 16)
    chosen = {f: pick(sets, f) for f in FAMILIES}
    take = lambda k, f: getattr(sets[f], k)[chosen[f]][None]  # noqa: E731
    ps = ProblemSet(**{k: np.concatenate([take(k, f) for f in FAMILIES])
                       for k in ("occ", "start", "goal", "oracle")})
    occ, start, goal, oracle = ps.occ, ps.start, ps.goal, ps.oracle
    cfg = evaluate.EvalConfig(seeds=a.runs, iterations=a.iterations, seed=a.seed,
                              ompl_problems=0, stop_at_target=None if a.full_runs else 1.01)
    res = evaluate.evaluate_problems(state, ps, jax.random.key(a.seed), cfg=cfg,
                                     methods=METHODS, disk_radius=checkpoint.disk_radius(meta))
    scores = to_json(res.scores)
    rows = {}
    for b, fam in enumerate(FAMILIES):
        rows[fam] = dict(
            problem=dict(index=chosen[fam], start=start[b].tolist(), goal=goal[b].tolist(),
                         optimal_cost=float(res.opt_cost[b]),
                         seen=sets[fam].group == "seen"),
            heuristic={k: v[b] for k, v in scores.items()},
            methods={m: {f: stats(get(res.runs[m])[:, b]) for f, get in FIELDS}
                     for m in METHODS},
        )
    out = Path(a.out)
    summ = dict(date=datetime.datetime.now().isoformat(timespec="seconds"),
                machine=machine.describe(),
                checkpoint=dict(path=a.checkpoint, step=meta["step"]), runs=a.runs,
                iterations=a.iterations, heuristic_prob=cfg.heuristic_prob,
                stop_at_target=cfg.stop_at_target, problems=rows)
    summ = to_json(summ)
    write_json_atomic(out / "four_maps.json", summ)
    (out / "four_maps.md").write_text(markdown(summ))
    viz.save_four_maps(out / "four_maps.png", occ, start, goal, res.heuristic, oracle,
                       FAMILIES)
    viz.save_box_plots(out / "four_maps_box.png",
                       {m: {"first_iter": r.first_iter, "hit_1.05": r.near_optimal}
                        for m, r in res.runs.items()}, FAMILIES, METHODS,
                       ("first_iter", "hit_1.05"), a.iterations)
    print(markdown(summ))


def markdown(summ: dict) -> str:
    def cell(s):
        f = lambda v: "never" if v is None or v == "inf" else f"{v:.0f}"  # noqa: E731
        return f"{f(s['median'])} ({f(s['q1'])}-{f(s['q3'])})"

    lines = [f"{summ['runs']} runs per method and map, {summ['iterations']} iterations, "
             f"heuristic_prob {summ['heuristic_prob']}; median (interquartile range) of "
             "iterations; `never`: not within the budget."
             + (f" Runs stop within {(summ['stop_at_target'] - 1) * 100:.0f} % of the optimum "
                "(the tightest target here), so the final cost is not known (`--full-runs` "
                "makes it)."
                if summ.get("stop_at_target") else ""), "",
             "| map | seen | optimum | method | first solution | within 10 % | within 5 % | "
             "within 1 % |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for fam, r in summ["problems"].items():
        for m, st in r["methods"].items():
            lines.append(f"| {fam} | {r['problem']['seen']} | {r['problem']['optimal_cost']:.1f}"
                         f" | {m} | {cell(st['first_iter'])} | {cell(st['hit_1.1'])} | "
                         f"{cell(st['hit_1.05'])} | {cell(st['hit_1.01'])} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
