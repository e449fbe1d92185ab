"""Time and summaries: what each method costs a problem, the heuristic's time included.

Time (``timing_summary``): the model's seconds per problem (batched and at batch 1) and each
method's seconds per iteration (its batched call, compilation left out), so that the planner
time HRRT* saves and the net of it after the model's time are known per problem. Wall time
(``wall_time``): every method's milliseconds per problem to a first path and to within 5 %,
the heuristic's time included, which is the comparison a user choosing a method needs; beside
the learned heuristic it holds two methods that learn nothing and know the map: HRRT* on the
near-optimal corridor computed on the spot (``hrrt_star_corridor``, the model's training
label) and the lattice search's path itself (``lattice_path``, no sampling at all).

Results are the typed containers of ``rgm_jax.evaluate.results`` (``Scores``, ``Runs``,
``SetResult``, ``SetSummary``).
"""

from __future__ import annotations

import jax
import numpy as np

from rgm_jax.evaluate import stats
from rgm_jax.evaluate.config import EvalConfig
from rgm_jax.evaluate.results import (
    ByDifficulty,
    GainRatio,
    MethodSummary,
    MethodTime,
    OmplCheck,
    SetResult,
    SetSummary,
    Success,
    Timing,
)
from rgm_jax.evaluate.runs import (
    CLASSICAL,
    LEARNED,
    METHODS,
    efficient,
    gain_ratio,
    key_rng,
    speedup,
)

DIFFICULTY = (("easy (< 300)", 0, 300), ("medium (300-1000)", 300, 1000),
              ("hard (> 1000)", 1000, np.inf))


def timing_summary(res: SetResult, budget: int) -> Timing | None:
    """Seconds per problem (means over problems): the model's inference, batched and at
    batch 1; RRT*'s and HRRT*'s planner time to a first path and to within 5 % (a problem's
    restricted mean iterations x its measured seconds per iteration, the batched call's time
    over the iterations its runs made, which ``iterations_run`` gives); and the net time HRRT*
    saves, RRT*'s planner time less HRRT*'s less the model's batch-1 time (one problem planned
    as it comes). None without both methods' runs or the model's times."""
    if not {"rrt_star", "hrrt_star"} <= set(res.runs) or res.infer1_s is None:
        return None
    rrt, hr = res.runs["rrt_star"], res.runs["hrrt_star"]
    t = lambda r, it: stats.restricted_mean(it, budget) * r.iter_s  # noqa: E731
    rf, hf = t(rrt, rrt.first_iter), t(hr, hr.first_iter)
    rn, hn = t(rrt, rrt.near_optimal), t(hr, hr.near_optimal)
    net_n = rn - hn - res.infer1_s
    return Timing(
        inference_batch1_s=float(np.mean(res.infer1_s)),
        inference_batched_s=float(np.mean(res.infer_s)),
        iteration_us={m: float(np.mean(r.iter_s) * 1e6) for m, r in res.runs.items()},
        rrt_first_s=float(np.mean(rf)), hrrt_first_s=float(np.mean(hf)),
        rrt_near_optimal_s=float(np.mean(rn)), hrrt_near_optimal_s=float(np.mean(hn)),
        net_saved_first_s=float(np.mean(rf - hf - res.infer1_s)),
        net_saved_near_optimal_s=float(np.mean(net_n)),
        net_positive_near_optimal=float(np.mean(net_n > 0)),
        iterations_run={m: float(np.mean(r.iters_run)) for m, r in res.runs.items()
                        if r.iters_run is not None})


def run_seconds(res: SetResult, method: str, budget: int, *, batched: bool = False):
    """Per run ``[S, B]`` of ``method``: the wall seconds to a first path and to within 5 % of
    the optimum, the heuristic's time included, and whether it got there:
    ``((first_s, first_ok), (near_s, near_ok))``. A planner's run takes min(iterations,
    budget) x its seconds per iteration (a censored run: the budget's time) plus the
    heuristic's seconds: the model's at batch 1 (``batched``: its batched share), the
    corridor's on one core, nothing for a given oracle or none. ``lattice_path`` takes its
    search's seconds, and gets there where its path exists (first) and is within 5 %."""
    if method == "lattice_path":
        lat = res.lattice
        S = next(iter(res.runs.values())).first_iter.shape[0] if res.runs else 1
        t = np.broadcast_to(lat.seconds, (S, len(lat.cost)))
        near = lat.cost <= 1.05 * res.opt_cost * (1 + 1e-9)
        return ((t, np.broadcast_to(np.isfinite(lat.cost), t.shape)),
                (t, np.broadcast_to(near, t.shape)))
    r = res.runs[method]
    h_s = _heuristic_s(res, method, batched)

    def t(it):
        return np.minimum(it, budget) * r.iter_s + h_s, it <= budget

    return t(r.first_iter), t(r.near_optimal)


def _heuristic_s(res: SetResult, method: str, batched: bool) -> np.ndarray | float:
    """Seconds ``[B]`` the heuristic ``method`` samples took: the model's (at batch 1, or its
    batched share), the corridor's; 0 for none or a given oracle."""
    h = {"model": res.infer_s if batched else res.infer1_s,
         "corridor": res.corridor_s}.get(METHODS[method][1])
    return 0.0 if h is None else h


# A method is a candidate for "the fastest" only if its success at 5 % is within this of the
# best candidate's: a censored run costs only the budget's time, so a method that gives up
# early would otherwise look fast.
SUCCESS_TOL = 0.02


def fastest(rows, names, tol: float = SUCCESS_TOL) -> str:
    """Of ``names`` in ``rows`` (method -> ``MethodTime``, or its JSON), the one with the
    smallest mean milliseconds to within 5 % among those whose success at 5 % is within
    ``tol`` of the best of them."""
    get = lambda m, k: (rows[m]["near_optimal"][k] if isinstance(rows[m], dict)  # noqa: E731
                        else getattr(rows[m].near_optimal, k))
    names = [m for m in names if m in rows]
    top = max(get(m, "success") for m in names)
    return min((m for m in names if get(m, "success") >= top - tol),
               key=lambda m: get(m, "mean"))


def wall_time(res: SetResult, key: jax.Array, cfg: EvalConfig = EvalConfig()) -> dict:
    """The fields of ``SetSummary`` on wall time (empty without RRT*'s runs):

    - ``wall_time``: every method's milliseconds per problem to a first path and to within
      5 %, the heuristic's time included (``run_seconds``; the model's methods once more as
      "<method>/batched" with its batched time), with RRT*'s time over each as speedups;
    - ``learned_wins_near_optimal``: the share of problems on which a learned method (the
      model at batch 1) is within 5 % sooner, as a mean over its runs, than every method in
      ``CLASSICAL``;
    - ``best_classical``: the method of ``CLASSICAL`` that ``fastest`` picks on these
      problems, and ``learned_vs_best_classical``: its time over each learned row's (paired,
      as every speedup: > 1, the learned method is sooner). Picking the best on the same
      problems favours the classical side a little. ``learned_vs_classical``: the same
      against every method in ``CLASSICAL`` (``[classical][learned row]``).

    The model's methods are left out without the model's time."""
    if "rrt_star" not in res.runs:
        return {}
    T, mid = cfg.iterations, res.map_id
    rng = lambda: key_rng(key)  # noqa: E731
    tsp = lambda b, x: stats.time_speedup(  # noqa: E731
        b[0], x[0], b[1], x[1], rng(), map_id_B=mid, n_boot=cfg.n_boot)
    base = run_seconds(res, "rrt_star", T)
    rows, near = {}, {}
    for m in METHODS:
        if not (m in res.runs or (m == "lattice_path" and res.lattice is not None)) or (
                METHODS[m][1] == "model" and res.infer1_s is None):
            continue
        for batched in (False, True) if METHODS[m][1] == "model" else (False,):
            first, near_m = run_seconds(res, m, T, batched=batched)
            est = lambda x: stats.estimate(1e3 * x[0], x[1], rng(), map_id_B=mid,  # noqa: E731
                                           n_boot=cfg.n_boot)
            other = {} if m == "rrt_star" else dict(first_speedup=tsp(base[0], first),
                                                    near_optimal_speedup=tsp(base[1], near_m))
            name = f"{m}/batched" if batched else m
            rows[name] = MethodTime(
                heuristic_ms=float(np.mean(_heuristic_s(res, m, batched)) * 1e3),
                first=est(first), near_optimal=est(near_m), **other)
            near[name] = near_m
    out = {"wall_time": rows}
    learned = [m for m in rows if m.split("/")[0] in LEARNED]
    if learned and all(m in rows for m in CLASSICAL):
        per = lambda m: np.mean(near[m][0], axis=0)  # noqa: E731
        out["learned_wins_near_optimal"] = float(np.mean(
            np.min([per(m) for m in LEARNED if m in rows], axis=0)
            < np.min([per(m) for m in CLASSICAL], axis=0)))
        best = fastest(rows, CLASSICAL)
        out["best_classical"] = best
        out["learned_vs_classical"] = {c: {m: tsp(near[c], near[m]) for m in learned}
                                       for c in CLASSICAL}
        out["learned_vs_best_classical"] = out["learned_vs_classical"][best]
    return out


def summarise(res: SetResult, key: jax.Array, cfg: EvalConfig = EvalConfig(),
              group: str | None = None) -> SetSummary:
    """The numbers of ``evaluate_problems`` a table shows, every one on the same problems:

    - ``maps``, ``problems``, ``runs`` (per method) behind the table;
    - mean heuristic scores (safe, connected, efficient, ...: shares of problems);
    - per method: success at the budget (a first path; within 5 %), the restricted mean
      iterations to each, and first-path success within 1/8, 1/4, 1/2 and all of the budget;
      beside RRT*, the speedups to the first path and to within 5 % (``stats.speedup``);
    - ``informed_near_optimal_speedup``: HRRT* + informed against Informed RRT* (the learned
      heuristic against the best planner that learns nothing), to within 5 %;
    - ``by_difficulty``: HRRT*'s speedups on the problems whose RRT* restricted mean to a
      first path is under 300 iterations, 300-1000, and over 1000;
    - ``timing`` (``timing_summary``) and the OMPL check, where their runs exist;
    - ``wall_time``: every method's milliseconds per problem, its heuristic's included,
      ``learned_wins_near_optimal``, ``best_classical`` and ``learned_vs_best_classical``
      (``wall_time``); ``lattice_cost_ratio``: the lattice
      path's length over the optimum (mean, interval, median; success: a path exists)."""
    base = res.runs["rrt_star"]
    T = cfg.iterations
    map_id = res.map_id

    def sp(b, n, mask=slice(None)):
        return speedup(b[:, mask], n[:, mask], key, T, map_id_B=map_id[mask],
                       n_boot=cfg.n_boot)

    runs = res.runs
    scores = res.scores
    if "hrrt_star" in runs:
        scores = scores.replace(efficient=efficient(scores, base, runs["hrrt_star"], T))
    methods = {}
    for name, r in runs.items():
        other = {} if name == "rrt_star" else dict(
            first_solution_speedup=sp(base.first_iter, r.first_iter),
            near_optimal_speedup=sp(base.near_optimal, r.near_optimal))
        methods[name] = MethodSummary(
            success={str(b): float(np.mean(r.first_iter <= b))
                     for b in (T // 8, T // 4, T // 2, T)},
            success_at_budget=Success(first=stats.success(r.first_iter, T),
                                      near_optimal=stats.success(r.near_optimal, T)),
            restricted_mean_first_iter=float(np.mean(stats.restricted_mean(r.first_iter, T))),
            restricted_mean_near_optimal_iter=float(np.mean(stats.restricted_mean(
                r.near_optimal, T))),
            **other)
    out = dict(problems=len(res), maps=int(len(np.unique(map_id))),
               runs=int(base.first_iter.size), budget=T, heuristic=scores.mean(),
               methods=methods, group=group, timing=timing_summary(res, T),
               **wall_time(res, key, cfg))
    if res.lattice is not None:
        ratio = res.lattice.cost / res.opt_cost
        out["lattice_cost_ratio"] = stats.estimate(
            np.where(np.isfinite(ratio), ratio, np.nan)[None], np.isfinite(ratio)[None],
            key_rng(key), map_id_B=map_id, n_boot=cfg.n_boot)
    if res.oracle_scores is not None:
        out["oracle_heuristic"] = res.oracle_scores.mean()
    if "hrrt_star" in methods:
        out["first_solution_speedup"] = methods["hrrt_star"].first_solution_speedup
        out["near_optimal_speedup"] = methods["hrrt_star"].near_optimal_speedup
    if {"informed_rrt_star", "hrrt_star_informed"} <= set(runs):
        out["informed_near_optimal_speedup"] = sp(runs["informed_rrt_star"].near_optimal,
                                                  runs["hrrt_star_informed"].near_optimal)
    if "hrrt_star" in runs:
        hard = stats.restricted_mean(base.first_iter, T)
        hr = runs["hrrt_star"]
        out["by_difficulty"] = {}
        for label, lo, hi in DIFFICULTY:
            mask = np.flatnonzero((hard >= lo) & (hard < hi))
            out["by_difficulty"][label] = ByDifficulty(
                problems=int(len(mask)),
                first_solution_speedup=sp(base.first_iter, hr.first_iter, mask),
                near_optimal_speedup=sp(base.near_optimal, hr.near_optimal, mask))
    if {"hrrt_star", "hrrt_star_oracle"} <= set(methods):
        o, m = methods["hrrt_star_oracle"], methods["hrrt_star"]
        out["oracle_gain_ratio"] = GainRatio(
            first_solution_speedup=gain_ratio(o.first_solution_speedup.median,
                                              m.first_solution_speedup.median),
            near_optimal_speedup=gain_ratio(o.near_optimal_speedup.median,
                                            m.near_optimal_speedup.median))
    if res.ompl is not None:
        # the same problems (the first n) and budgets: is our RRT* baseline a fair one?
        idx = res.ompl_problems
        ours, om = base.take(idx), res.ompl
        rm = lambda it: float(np.mean(stats.restricted_mean(it, T)))  # noqa: E731
        out["ompl_check"] = OmplCheck(
            problems=len(idx), runs=int(om.first_iter.size),
            ompl_restricted_mean_first_iter=rm(om.first_iter),
            ours_restricted_mean_first_iter=rm(ours.first_iter),
            ompl_restricted_mean_near_optimal_iter=rm(om.near_optimal),
            ours_restricted_mean_near_optimal_iter=rm(ours.near_optimal),
            ompl_success=float(np.mean(om.success)), ours_success=float(np.mean(ours.success)),
            first_solution_ratio=speedup(om.first_iter, ours.first_iter, key, T,
                                         map_id_B=map_id[idx], n_boot=cfg.n_boot),
            near_optimal_ratio=speedup(om.near_optimal, ours.near_optimal, key, T,
                                       map_id_B=map_id[idx], n_boot=cfg.n_boot))
    return SetSummary(**out)
