"""Which run, and which checkpoint of it, plans best on the validation split?

Model selection by planning gain, not by IoU (issue 14). For every ``--checkpoint`` (a run or
checkpoint directory, ``DIR@STEP`` for one of its steps), on ``--per-family`` problems of
every family of the dataset's ``--split``: its heuristic's IoU with the ground truth and its
4-connectivity, and HRRT* (the evaluation's settings) against RRT* on the same seeds (RRT* is
planned once): median speedups to the first path and to within 5 % of the optimum, over all
problems, over the seen and the unseen families, and over mazes, with bootstrap intervals.

The rule, fixed before the runs: the largest median speedup to within 5 % over every
problem of the split (every family counts). Writes results/{--name}.{json,md}.

    python experiments/choose_run.py --data data/small_v2_corridor --split val \\
        --checkpoint RUN_A --checkpoint RUN_B@1500 --name pilots
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from rgm_jax.machine import split_cpu_into_devices

split_cpu_into_devices()  # before jax loads: plan_batch shards the problems over every core

import jax  # noqa: E402
import numpy as np  # noqa: E402

from rgm_jax import evaluate, machine  # noqa: E402
from rgm_jax.evaluate import report as eval_report  # noqa: E402
from rgm_jax.evaluate import suite as eval_suite  # noqa: E402
from rgm_jax.evaluate.results import ProblemSet  # noqa: E402
from rgm_jax.io_utils import to_json, write_json_atomic, write_text_atomic  # noqa: E402
from rgm_jax.train import checkpoint  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", action="append", required=True,
                    help="DIR or DIR@STEP (repeat for several)")
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="val", choices=("val", "test"))
    ap.add_argument("--per-family", type=int, default=32)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--iterations", type=int, default=evaluate.EvalConfig.iterations)
    ap.add_argument("--heuristic-prob", type=float, default=evaluate.EvalConfig.heuristic_prob)
    ap.add_argument("--out", default="experiments/results")
    ap.add_argument("--step", type=float, default=evaluate.EvalConfig.step,
                    help="the planner's step in cells (scale it with the map: 9.42 at 201)")
    ap.add_argument("--goal-radius", type=float, default=evaluate.EvalConfig.goal_radius)
    ap.add_argument("--name", default="choose_run")
    a = ap.parse_args()

    sets = eval_suite.dataset_sets(a.data, a.per_family, a.split)
    names = list(sets)
    cat = lambda k: np.concatenate([getattr(sets[f], k) for f in names])  # noqa: E731
    ps = ProblemSet(occ=cat("occ"), start=cat("start"), goal=cat("goal"), oracle=cat("oracle"))
    fam = np.concatenate([[f] * len(sets[f]) for f in names])
    groups = {"all": np.ones(len(fam), bool),
              **{g: np.isin(fam, [f for f in names if sets[f].group == g])
                 for g in ("seen", "unseen")},
              "maze": fam == "maze"}
    cfg = evaluate.EvalConfig(seeds=a.seeds, iterations=a.iterations, ompl_problems=0,
                              heuristic_prob=a.heuristic_prob, step=a.step,
                              goal_radius=a.goal_radius)
    key = jax.random.key(0)
    base = None
    rows = []
    for spec in a.checkpoint:
        state, meta = checkpoint.load_spec(spec)
        methods = ("hrrt_star",) if base is not None else ("rrt_star", "hrrt_star")
        res = evaluate.evaluate_problems(state, ps, key, cfg=cfg, methods=methods,
                                         disk_radius=checkpoint.disk_radius(meta))
        if base is None:
            base, opt, map_id = res.runs["rrt_star"], res.opt_cost, res.map_id
            ps = dataclasses.replace(ps, opt_cost=opt)
        new = res.runs["hrrt_star"]
        row = dict(checkpoint=spec, step=meta["step"],
                   config=dict(step_stats=state.config.step_stats,
                               step_gru=state.config.step_gru, T=state.config.T,
                               T_infer=state.config.infer_steps,
                               enc_widths=state.config.enc_widths, n_res=state.config.n_res,
                               g_params=sum(x.size for x in jax.tree.leaves(state.g_params))),
                   iou={g: float(res.scores.iou[i].mean()) for g, i in groups.items()},
                   connected={g: float(res.scores.connected[i].mean())
                              for g, i in groups.items()})
        for target, it in (("first", lambda r: r.first_iter),
                           ("near_optimal", lambda r: r.near_optimal)):
            row[target] = {g: evaluate.speedup(it(base)[:, i], it(new)[:, i], key,
                                               cfg.iterations, map_id_B=map_id[i])
                           for g, i in groups.items()}
        rows.append(to_json(row))
        print(spec, row["iou"]["all"], row["near_optimal"]["all"].median,
              row["first"]["all"].median, flush=True)
    best = max(range(len(rows)), key=lambda k: rows[k]["near_optimal"]["all"]["median"] or 0)
    summ = to_json(dict(data=str(a.data), split=a.split, per_family=a.per_family,
                        problems={g: int(i.sum()) for g, i in groups.items()},
                        seeds=a.seeds, iterations=a.iterations, step=a.step,
                        goal_radius=a.goal_radius, heuristic_prob=a.heuristic_prob, rows=rows,
                        chosen=rows[best]["checkpoint"], machine=machine.one_line()))
    out = Path(a.out)
    write_json_atomic(out / f"{a.name}.json", summ)
    write_text_atomic(out / f"{a.name}.md", markdown(summ))


def markdown(summ: dict) -> str:
    n = summ["problems"]
    f = eval_report.fmt_speedup
    md = [f"{summ['split']} split of `{summ['data']}`: {n['all']} problems ({n['seen']} seen, "
          f"{n['unseen']} unseen, {n['maze']} mazes), {summ['seeds']} seeds, "
          f"{summ['iterations']} iterations, heuristic_prob {summ['heuristic_prob']}; RRT* "
          "and HRRT* on the same seeds. Speedups: median over problems of RRT*'s restricted "
          "mean over HRRT*'s, 95 % bootstrap interval over maps and runs. Chosen by the "
          f"largest median speedup to within 5 % over all problems: **{summ['chosen']}**.", "",
          "| checkpoint | step | G params | IoU all / unseen / maze | maze conn. | "
          "first path all | first path unseen | first path maze | 5 % all | 5 % seen | "
          "5 % unseen |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in summ["rows"]:
        iou, n_g = r["iou"], r["config"].get("g_params")  # rows written before it: no count
        md.append(f"| `{r['checkpoint']}` | {r['step']} | "
                  f"{'' if n_g is None else f'{n_g:,}'.replace(',', ' ')} | {iou['all']:.3f} / "
                  f"{iou['unseen']:.3f} / {iou['maze']:.3f} | {r['connected']['maze']:.2f} | "
                  f"{f(r['first']['all'])} | {f(r['first']['unseen'])} | "
                  f"{f(r['first']['maze'])} | {f(r['near_optimal']['all'])} | "
                  f"{f(r['near_optimal']['seen'])} | {f(r['near_optimal']['unseen'])} |")
    md.append("")
    md.append(f"Machine: {summ['machine']}.")
    return "\n".join(md) + "\n"


if __name__ == "__main__":
    main()
