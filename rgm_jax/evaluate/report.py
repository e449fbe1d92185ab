"""The evaluation's report: estimates formatted, the wall-time table, ``eval.md``."""

from __future__ import annotations

import dataclasses

from rgm_jax import machine
from rgm_jax.io_utils import to_json


def _interval(obj, value: str, ci: str, fmt: str = "{:.2f}") -> str:
    """"value [low, high]" of a result (a dataclass or its JSON) whose fields ``value`` and
    ``ci`` hold a number and its interval; "n/a" without one."""
    if dataclasses.is_dataclass(obj):
        obj = to_json(obj)
    if not obj or obj.get(value) is None:
        return "n/a"
    lo, hi = obj[ci]
    return f"{_f(obj[value], fmt)} [{_f(lo, fmt)}, {_f(hi, fmt)}]"


def fmt_speedup(sp) -> str:
    """"median [low, high]" of a ``stats.Speedup`` or its JSON; "n/a" without one."""
    return _interval(sp, "median", "ci95")


def fmt_ratio_of_means(sp) -> str:
    """"ratio [low, high]" of a speedup's ratio of means; "n/a" without one."""
    return _interval(sp, "ratio_of_means", "ratio_of_means_ci95")


def fmt_estimate(e, fmt="{:.1f}") -> str:
    """"mean [low, high]" of a ``stats.Estimate`` or its JSON."""
    return _interval(e, "mean", "ci95", fmt)


# How the wall-time tables name the methods (and the order they come in).
METHOD_LABELS = {
    "rrt_star": "RRT*",
    "informed_rrt_star": "Informed RRT*",
    "lattice_path": "lattice path (no sampling)",
    "hrrt_star_corridor": "HRRT*, corridor computed",
    "hrrt_star": "HRRT*, model at batch 1",
    "hrrt_star/batched": "HRRT*, model batched",
    "hrrt_star_informed": "HRRT* + informed, model at batch 1",
    "hrrt_star_informed/batched": "HRRT* + informed, model batched",
    "hrrt_star_oracle": "HRRT*, oracle (given, not timed)",
}

WALL_TIME_NOTE = (
    "Milliseconds per problem, the heuristic's own time included: per run the planner's "
    "iterations to the target x its seconds per iteration (the batched call's time over the "
    "iterations its runs made, compilation left out: all of the machine's cores at once), or "
    "the budget's time for a run that missed it (censored: what the problem cost, solved or "
    "not), plus the heuristic's time: the model one problem at a time or its share of a "
    "batch, the corridor on one core (numpy), the oracle not counted (it is the dataset's "
    "ground truth). The lattice path is the answer of one lattice search, timed on one "
    "core; it reaches 5 % where its length is within 5 % of the optimum. Mean over problems "
    "[95 % two-level bootstrap interval] and median; success = share of runs that reached "
    "the target. Speedup in time = RRT*'s time over the method's: median over problems of "
    "the ratios, and the ratio of the means (what a user pays on average); beside them the "
    "same two for iterations.")


def wall_time_rows(summ_groups: dict) -> list[str]:
    """The wall-time table of eval.json's groups (``SetSummary.wall_time``)."""
    rows = ["| group | method | heuristic ms | to first path: ms mean [95 %] | median | "
            "success | to within 5 %: ms mean [95 %] | median | success | "
            "time speedup 5 %: median of ratios | ratio of means | "
            "iteration speedup 5 %: median / ratio of means |",
            "| --- " * 12 + "|"]
    for g, r in summ_groups.items():
        if not r.get("wall_time"):
            continue
        wt, it = r["wall_time"], r["methods"]
        for m, label in METHOD_LABELS.items():
            if m not in wt:
                continue
            t = wt[m]
            f, n = t["first"], t["near_optimal"]
            isp = it.get(m.split("/")[0], {}).get("near_optimal_speedup")
            its = "n/a" if m == "lattice_path" else ("1 (base)" if m == "rrt_star" else
                                                      f"{_f((isp or {}).get('median'))} / "
                                                      f"{_f((isp or {}).get('ratio_of_means'))}")
            base = m == "rrt_star"
            rows.append(
                f"| {g} | {label} | {t['heuristic_ms']:.1f} | {fmt_estimate(f)} | "
                f"{_f(f['median'], '{:.1f}')} | {_f(f['success'])} | {fmt_estimate(n)} | "
                f"{_f(n['median'], '{:.1f}')} | {_f(n['success'])} | "
                f"{'1 (base)' if base else fmt_speedup(t.get('near_optimal_speedup'))} | "
                f"{'1 (base)' if base else fmt_ratio_of_means(t.get('near_optimal_speedup'))} | "
                f"{its} |")
    return rows


def _f(v, fmt="{:.2f}") -> str:
    return "n/a" if v is None else v if isinstance(v, str) else fmt.format(v)


def markdown(summ) -> str:
    """Tables of an eval summary (an ``EvalSummary`` or eval.json's content): per group, then
    per family, then time, then the OMPL check."""
    if dataclasses.is_dataclass(summ):
        summ = to_json(summ)
    cfg = summ["config"]
    fallback = cfg.get("fallback_after")  # absent: None (to_json drops it), or an older file
    fallback = ("" if fallback is None else
                f"; a run without a path by iteration {fallback} samples no heuristic from then "
                "on (fallback_after)")
    lines = [f"Seeds {cfg['seeds']} per problem and method, a budget of {cfg['iterations']} "
             f"iterations, heuristic_prob {cfg['heuristic_prob']}, sampling "
             f"{cfg.get('heuristic_mode', 'proportional')}{fallback}. Runs that miss the budget "
             "are censored there: speedup = median over problems of (RRT*'s restricted mean "
             "iterations / the method's), 95 % two-level bootstrap interval (maps, then runs); "
             "every method on the same problems. Success = share of runs within the budget. "
             "Connected: 4-connected (the planner's grid), on the heuristic's free cells. "
             "Oracle gap = the oracle's median speedup / the model's (1: the model does as well "
             "as the ground truth). HRRT*+inf. vs Informed: the learned heuristic against the "
             "best sampling planner that learns nothing, HRRT* + informed sampling over "
             "Informed RRT*. Corridor: HRRT* on the near-optimal corridor computed from the "
             "problem (equal to the oracle where the ground truth is that corridor at the "
             "planning resolution). Lattice path: the length of the lattice search's path "
             "over the optimum, mean [95 %]. Every speedup's ratio of means, and every "
             "method's wall time, are in \"Wall time\" below.", ""]
    sources = dict.fromkeys(r.get("source") for r in summ["families"].values())
    lines += ["Problems from: " + "; ".join(f"`{s}`" for s in sources if s) + ".", ""]
    if summ.get("wall_s") is not None and summ.get("machine"):
        lines += [f"The whole evaluation took {summ['wall_s'] / 60:.1f} min on "
                  f"{machine.one_line(summ['machine'])}.", ""]
    for title, rows in (("Groups", summ["groups"]), ("Families", summ["families"])):
        lines += [f"## {title}", "", "| set | maps | problems | runs | safe | connected | "
                  "safe & conn. | IoU GT / corridor | HRRT* first | HRRT* 5 % | "
                  "success 5 % RRT* / HRRT* | "
                  "oracle first | oracle 5 % | oracle gap first / 5 % | Informed RRT* 5 % | "
                  "HRRT*+inf. vs Informed 5 % | corridor 5 % | lattice path length / opt. |",
                  "| --- " * 18 + "|"]
        for name, r in rows.items():
            h, m = r["heuristic"], r["methods"]
            sp = lambda k, f, m=m: fmt_speedup(m.get(k, {}).get(f))  # noqa: E731
            ok = lambda k, m=m: _f(m.get(k, {}).get("success_at_budget", {}).get(  # noqa: E731
                "near_optimal"))
            gap = r.get("oracle_gain_ratio", {})
            lines.append(
                f"| {name} | {r.get('maps', 'n/a')} | {r['problems']} | {r.get('runs', 'n/a')} | "
                f"{h['safe']:.2f} | {h['connected']:.2f} | "
                f"{h['safe_and_connected']:.2f} | {_f(h.get('iou'))} / "
                f"{_f(h.get('iou_corridor'))} | "
                f"{sp('hrrt_star', 'first_solution_speedup')} | "
                f"{sp('hrrt_star', 'near_optimal_speedup')} | "
                f"{ok('rrt_star')} / {ok('hrrt_star')} | "
                f"{sp('hrrt_star_oracle', 'first_solution_speedup')} | "
                f"{sp('hrrt_star_oracle', 'near_optimal_speedup')} | "
                f"{_f(gap.get('first_solution_speedup'))} / "
                f"{_f(gap.get('near_optimal_speedup'))} | "
                f"{sp('informed_rrt_star', 'near_optimal_speedup')} | "
                f"{fmt_speedup(r.get('informed_near_optimal_speedup'))} | "
                f"{sp('hrrt_star_corridor', 'near_optimal_speedup')} | "
                f"{fmt_estimate(r.get('lattice_cost_ratio'), '{:.3f}')} |")
        lines.append("")
    diff = {n: r["by_difficulty"] for n, r in summ["groups"].items() if "by_difficulty" in r}
    if diff:
        lines += ["## By difficulty", "",
                  "HRRT*'s speedups on the problems grouped by RRT*'s restricted mean "
                  "iterations to a first path (a first path has room to come sooner only where "
                  "RRT* needs long for it).", "",
                  "| group | difficulty | problems | HRRT* first | HRRT* 5 % |",
                  "| --- | --- | --- | --- | --- |"]
        for n, d in diff.items():
            for label, r in d.items():
                lines.append(f"| {n} | {label} | {r['problems']} | "
                             f"{fmt_speedup(r['first_solution_speedup'])} | "
                             f"{fmt_speedup(r['near_optimal_speedup'])} |")
        lines.append("")
    times = {n: r["timing"] for n, r in summ["groups"].items() if "timing" in r}
    if times:
        ms = lambda v: _f(v * 1e3, "{:.1f}")  # noqa: E731
        lines += ["## Time", "",
                  "Milliseconds per problem, means over the group's problems. Model: the "
                  "generator's T passes, one problem at a time and in batches of up to 64. "
                  "Planner: wall time per iteration of one run (the batched call's time, "
                  "compilation left out, over the iterations its runs made: all of this "
                  "machine's cores at once) x the problem's restricted mean iterations. "
                  "Iterations a run made: the mean over runs (the budget, less where runs "
                  "stopped at their target). Net saved: RRT*'s "
                  "planner time less HRRT*'s less the model's batch-1 time; > 0 is a gain.", "",
                  "| group | model batch 1 / batched | us per iteration RRT* / HRRT* | "
                  "iterations a run made RRT* / HRRT* | "
                  "planner to first RRT* / HRRT* | planner to 5 % RRT* / HRRT* | "
                  "net saved first | net saved 5 % | share with net gain 5 % |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for n, t in times.items():
            us, ran = t["iteration_us"], t.get("iterations_run") or {}
            lines.append(
                f"| {n} | {ms(t['inference_batch1_s'])} / {ms(t['inference_batched_s'])} | "
                f"{_f(us.get('rrt_star'), '{:.1f}')} / {_f(us.get('hrrt_star'), '{:.1f}')} | "
                f"{_f(ran.get('rrt_star'), '{:.0f}')} / {_f(ran.get('hrrt_star'), '{:.0f}')} | "
                f"{ms(t['rrt_first_s'])} / {ms(t['hrrt_first_s'])} | "
                f"{ms(t['rrt_near_optimal_s'])} / {ms(t['hrrt_near_optimal_s'])} | "
                f"{ms(t['net_saved_first_s'])} | {ms(t['net_saved_near_optimal_s'])} | "
                f"{t['net_positive_near_optimal']:.2f} |")
        lines.append("")
    if any(r.get("wall_time") for r in summ["groups"].values()):
        lines += ["## Wall time", "", WALL_TIME_NOTE, ""] + wall_time_rows(summ["groups"])
        wins = {n: r["learned_wins_near_optimal"] for n, r in summ["groups"].items()
                if r.get("learned_wins_near_optimal") is not None}
        if wins:
            lines += ["", "Share of problems on which a learned method (HRRT* or HRRT* + "
                      "informed, the model at batch 1) reaches 5 % sooner than every method "
                      "that learns nothing (RRT*, Informed RRT*, the corridor, the lattice "
                      "path): " + ", ".join(f"{n} {v:.2f}" for n, v in wins.items()) + "."]
        vs = {n: r for n, r in summ["groups"].items() if r.get("learned_vs_best_classical")}
        if vs:
            lines += ["", "The fastest method that learns nothing (the smallest mean to 5 % "
                      "of those whose success at 5 % is within 2 points of the best one's, "
                      "picked on the same problems) against each learned one: its time over "
                      "the learned method's, median of ratios / ratio of means (> 1: the "
                      "learned method is sooner).", "",
                      "| group | fastest that learns nothing | learned method | median of "
                      "ratios | ratio of means |", "| --- " * 5 + "|"]
            for n, r in vs.items():
                for m, v in r["learned_vs_best_classical"].items():
                    lines.append(f"| {n} | {METHOD_LABELS.get(r['best_classical'])} | "
                                 f"{METHOD_LABELS.get(m, m)} | {fmt_speedup(v)} | "
                                 f"{fmt_ratio_of_means(v)} |")
            # the model's own label, computed on the spot, where it is not the fastest
            corr = "hrrt_star_corridor"
            for n, r in vs.items():
                if r["best_classical"] != corr and corr in (r.get("learned_vs_classical") or {}):
                    for m, v in r["learned_vs_classical"][corr].items():
                        lines.append(f"| {n} | {METHOD_LABELS.get(corr)} (not the fastest) | "
                                     f"{METHOD_LABELS.get(m, m)} | {fmt_speedup(v)} | "
                                     f"{fmt_ratio_of_means(v)} |")
        lines.append("")
    checks = {n: r["ompl_check"] for n, r in summ["groups"].items() if "ompl_check" in r}
    if checks:
        lines += ["## The RRT* baseline against OMPL's RRTstar", "",
                  "The same problems (the first few of each family), settings and budget; "
                  "ratio = median over problems of OMPL's restricted mean iterations / ours "
                  "(> 1: OMPL needs more, so our baseline is not a slow one). OMPL's iterations "
                  f"to 5 % are known to {cfg['ompl_record_every']} iterations.", "",
                  "| group | problems | runs | first iter OMPL / ours | 5 % iter OMPL / ours | "
                  "ratio first | ratio 5 % | success OMPL / ours |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for n, c in checks.items():
            lines.append(
                f"| {n} | {c['problems']} | {c['runs']} | "
                f"{_f(c['ompl_restricted_mean_first_iter'], '{:.0f}')} / "
                f"{_f(c['ours_restricted_mean_first_iter'], '{:.0f}')} | "
                f"{_f(c['ompl_restricted_mean_near_optimal_iter'], '{:.0f}')} / "
                f"{_f(c['ours_restricted_mean_near_optimal_iter'], '{:.0f}')} | "
                f"{fmt_speedup(c['first_solution_ratio'])} | "
                f"{fmt_speedup(c['near_optimal_ratio'])} | "
                f"{c['ompl_success']:.2f} / {c['ours_success']:.2f} |")
        lines.append("")
    return "\n".join(lines)
