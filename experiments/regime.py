"""Is there a regime where the learned heuristic pays in wall time? The problems on finer grids.

The model sees every map resampled to its 64 x 64 input, so its cost does not grow with the
map; the lattice search and the corridor (two lattice searches) grow with the number of
cells, and the planner's collision checks with the length of a step in cells. So the same
``--per-family`` test problems of every family are planned at ``--scales`` k: each cell
becomes k x k cells (``np.kron``), start and goal and the planner's step and goal radius
scale by k, and the exact optimum by k exactly (the obstacle region is the same set, scaled).
The model's input is the same at every k (checked: area resampling of a k-fold upsampled map
gives the map back), so its heuristic and HRRT*'s iterations move only with the planner's
geometry at the finer grid. Every method of ``rgm-jax eval`` runs at every k with its time
counted (``evaluate.wall_time``); per scale and group, each method's milliseconds per problem
to within 5 % and the share of problems on which a learned method is within 5 % sooner than
every method that learns nothing (``learned_wins_near_optimal``).

The statistic, fixed before the run: a regime pays where, in a group, HRRT* with the model
(at batch 1, or batched) is the pick of ``evaluate.fastest`` among all seven methods (the
oracle excluded: it is not available to a user): the smallest mean milliseconds to within
5 % of the methods whose success at 5 % is within 2 points of the best one's; and the paired
ratio of the fastest method that learns nothing over it, with its interval, says by how
much. Writes results/{--name}.{json,md}.

    python experiments/regime.py --data data/small_v2_corridor --scales 1,2,3
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from rgm_jax.machine import split_cpu_into_devices

split_cpu_into_devices()  # before jax loads: plan_batch shards the problems over every core

import numpy as np  # noqa: E402

from rgm_jax import encodings, evaluate, machine  # noqa: E402
from rgm_jax.evaluate import report as eval_report  # noqa: E402
from rgm_jax.evaluate import suite as eval_suite  # noqa: E402
from rgm_jax.io_utils import to_json, write_json_atomic, write_text_atomic  # noqa: E402
from rgm_jax.train import checkpoint  # noqa: E402

USER_METHODS = [m for m in eval_report.METHOD_LABELS if m != "hrrt_star_oracle"]


def scaled(s, k: int):
    """A ``ProblemSet`` with every cell k x k cells (start, goal and optimum scaled by k; the
    oracle, at the model's resolution, as it was)."""
    return s.replace(occ=np.kron(s.occ, np.ones((1, k, k), bool)), start=s.start * k,
                     goal=s.goal * k, opt_cost=s.opt_cost * k)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="checkpoints/small", help="DIR or DIR@STEP")
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test", choices=("val", "test"))
    ap.add_argument("--per-family", type=int, default=16)
    ap.add_argument("--skip", type=int, default=0,
                    help="leave out the first SKIP problems of each family (a confirmation "
                         "sample on other maps: the problems are spread one a map)")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0, help="EvalConfig.seed: the planning keys")
    ap.add_argument("--scales", default="1,2,3")
    ap.add_argument("--out", default="experiments/results")
    ap.add_argument("--name", default="regime", help="writes results/NAME.{json,md}")
    a = ap.parse_args()

    state, meta = checkpoint.load_spec(a.checkpoint)
    size = state.config.size
    sets = eval_suite.dataset_sets(a.data, a.per_family + a.skip, a.split)
    sets = {n: s.replace(occ=s.occ[a.skip:], start=s.start[a.skip:], goal=s.goal[a.skip:],
                         oracle=s.oracle[a.skip:]) for n, s in sets.items()}
    sets = {n: s.replace(opt_cost=evaluate.optimal_costs(s.occ, s.start, s.goal))
            for n, s in sets.items()}
    base = evaluate.EvalConfig(seeds=a.seeds, ompl_problems=0, seed=a.seed)
    out = {}
    for k in (int(x) for x in a.scales.split(",")):
        sk = {n: scaled(s, k) for n, s in sets.items()}
        for n, s in sk.items():  # the model sees the same maps at every scale
            if not np.array_equal(encodings.model_maps(s.occ, size),
                                  encodings.model_maps(sets[n].occ, size)):
                raise SystemExit(f"{n}: the model's input changes at scale {k}")
        cfg = dataclasses.replace(base, step=base.step * k, goal_radius=base.goal_radius * k)
        summ, _ = eval_suite.run(state, sk, cfg, disk_radius=checkpoint.disk_radius(meta),
                                 progress=False)
        H, W = next(iter(sk.values())).occ.shape[1:]
        out[f"{k}"] = dict(shape=[int(H), int(W)], step=cfg.step, goal_radius=cfg.goal_radius,
                           groups={g: dict(problems=r.problems, maps=r.maps, runs=r.runs,
                                           wall_time=r.wall_time,
                                           learned_wins_near_optimal=r.learned_wins_near_optimal,
                                           best_classical=r.best_classical,
                                           learned_vs_best_classical=r.learned_vs_best_classical)
                                   for g, r in summ.groups.items()},
                           families={f: dict(problems=r.problems,
                                             learned_wins_near_optimal=r.learned_wins_near_optimal,
                                             wall_time=r.wall_time)
                                     for f, r in summ.families.items()})
        print(k, {g: r.learned_wins_near_optimal for g, r in summ.groups.items()}, flush=True)
    summ = to_json(dict(checkpoint=str(a.checkpoint), checkpoint_step=meta["step"],
                        data=str(a.data), split=a.split, per_family=a.per_family,
                        skip=a.skip, seed=a.seed, seeds=a.seeds, iterations=base.iterations,
                        heuristic_prob=base.heuristic_prob, machine=machine.describe(),
                        scales=out))
    dest = Path(a.out)
    write_json_atomic(dest / f"{a.name}.json", summ)
    write_text_atomic(dest / f"{a.name}.md", markdown(summ))


def markdown(summ: dict) -> str:
    lab = eval_report.METHOD_LABELS
    shown = USER_METHODS
    skip = (f" (after the first {summ['skip']} of each family, one a map: other maps)"
            if summ.get("skip") else "")
    md = [f"{summ['per_family']} {summ['split']} problems a family{skip}, {summ['seeds']} "
          f"seeds (planning seed {summ.get('seed', 0)}), a "
          f"budget of {summ['iterations']} iterations, heuristic_prob "
          f"{summ['heuristic_prob']}; checkpoint `{summ['checkpoint']}` (step "
          f"{summ['checkpoint_step']}); {machine.one_line(summ['machine'])}. Milliseconds a "
          "problem to within 5 % (mean over problems [95 % two-level bootstrap]; the "
          "heuristic's time included, eval.md's \"Wall time\"); **bold**: the pick (the "
          "smallest mean of the methods whose success at 5 % is within "
          f"{evaluate.SUCCESS_TOL * 100:.0f} points of the best one's; the oracle left out). "
          "Learned wins: the share of problems on which HRRT* or HRRT* + informed (the "
          "model at batch 1) is within 5 % sooner than every method that learns nothing.", "",
          "| scale (grid) | group | problems | " + " | ".join(lab[m] for m in shown)
          + " | learned wins |", "| --- " * (len(shown) + 4) + "|"]
    for k, sc in summ["scales"].items():
        for g, r in sc["groups"].items():
            wt = r["wall_time"]
            pick = evaluate.fastest(wt, USER_METHODS)
            cells = []
            for m in shown:
                e = eval_report.fmt_estimate(wt[m]["near_optimal"]) if m in wt else "n/a"
                cells.append(f"**{e}**" if m == pick else e)
            md.append(f"| x{k} ({sc['shape'][0]} x {sc['shape'][1]}) | {g} | {r['problems']} "
                      f"| " + " | ".join(cells) + f" | {r['learned_wins_near_optimal']:.2f} |")
    learned = [m for m in shown if m.split("/")[0] in evaluate.LEARNED]
    md += ["", "Paired: the fastest method that learns nothing (picked as the bold one is, on "
           "the same problems: a choice that favours it a little) against each learned one, "
           "its time over the learned method's (> 1: the learned method is sooner): median of "
           "per-problem ratios [95 %] / ratio of means [95 %].", "",
           "| scale | group | fastest that learns nothing | " + " | ".join(
               lab[m] for m in learned) + " |", "| --- " * (len(learned) + 3) + "|"]
    for k, sc in summ["scales"].items():
        for g, r in sc["groups"].items():
            vs = r["learned_vs_best_classical"]
            md.append(f"| x{k} | {g} | {lab[r['best_classical']]} | " + " | ".join(
                f"{eval_report.fmt_speedup(vs[m])} / {eval_report.fmt_ratio_of_means(vs[m])}"
                for m in learned) + " |")
    md += ["", "Success at 5 % (share of runs) per method, and the learned wins by family:", "",
           "| scale | family | " + " | ".join(lab[m] for m in shown) + " | learned wins |",
           "| --- " * (len(shown) + 3) + "|"]
    for k, sc in summ["scales"].items():
        for f, r in sc["families"].items():
            wt = r["wall_time"]
            md.append(f"| x{k} | {f} | " + " | ".join(
                f"{wt[m]['near_optimal']['success']:.2f}" if m in wt else "n/a" for m in shown)
                + f" | {r['learned_wins_near_optimal']:.2f} |")
    return "\n".join(md) + "\n"


if __name__ == "__main__":
    main()
