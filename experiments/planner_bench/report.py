"""``bench.md``: the tables of ``bench.json``, each with the n it rests on."""

from __future__ import annotations

import math


def fmt(x, spec="{:.0f}", none="-"):
    if x is None:
        return none
    if isinstance(x, float) and math.isnan(x):
        return none
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return spec.format(x)


def _cells(summary: dict, its: list[int]) -> str:
    """``median (solved/n)`` per checkpoint; a median over more failures than solves is inf."""
    out = []
    for i in its:
        k = str(i)
        if k not in summary["cost_over_opt_at"]:
            out.append("-")
            continue
        m = summary["cost_over_opt_at"][k]
        out.append(
            f"{'inf' if m is None else f'{m:.3f}'} ({summary['solved_at'][k]}/{summary['n']})"
        )
    return " | ".join(out)


def _n_maps(problems: list[dict], idx) -> int:
    return len({problems[b]["map"] for b in idx})


def _jnp_row(label: str, B, r: dict, n: str) -> str:
    return (
        f"| {label} | {B} | {n} | {fmt(r['it_s_per_problem'])} | {fmt(r['it_s_aggregate'])} "
        f"| {fmt(r['it_s_aggregate_per_core'])} | {fmt(r.get('speedup_vs_ompl'), '{:.3f}x')} "
        f"| {fmt(r['cpu_util'], '{:.2f}')} | {fmt(r['compile_s'], '{:.1f}')} "
        f"| {fmt(r['time_to_first_s_median'], '{:.4f} s')} | {fmt(r['success_rate'], '{:.0%}')} "
        f"| {fmt(r['cost_over_opt_median'], '{:.3f}')} | {fmt(r['maxrss_mb_after'])} |"
    )


def _ompl_row(o: dict, n: str) -> str:
    return (
        f"| OMPL RRTstar (1 thread) | 1 x {len(o['problems'])} | {n} | {fmt(o['it_s'])} "
        f"| {fmt(o['it_s'])} | {fmt(o['it_s'])} | 1x | {fmt(o['cpu_util'], '{:.2f}')} | - "
        f"| {fmt(o['time_to_first_s_median'], '{:.4f} s')} | {fmt(o['success_rate'], '{:.0%}')} "
        f"| {fmt(o['cost_over_opt_median'], '{:.3f}')} | {fmt(o['maxrss_mb_after'])} |"
    )


THROUGHPUT_HEAD = [
    "| peer | B | n: maps / problems / timed runs | it/s per problem | aggregate it/s "
    "| aggregate it/s per core | speedup vs OMPL | CPU busy (cores) | compile s "
    "| median time to 1st solution | success | median cost / opt | peak RSS MB |",
    "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
]


def _n_jnp(problems, r) -> str:
    return f"{_n_maps(problems, range(r['B']))} / {r['B']} / {len(r['run_s'])}"


def _n_one_run_each(problems, idx) -> str:
    return f"{_n_maps(problems, idx)} / {len(idx)} / 1 each"


def _throughput(d: dict) -> list[str]:
    P, o, n = d["problems"], d["ompl"], d["numpy_reference"]
    L = ["## Throughput", "", *THROUGHPUT_HEAD]
    L += [_jnp_row("jnp rrt_star", B, r, _n_jnp(P, r)) for B, r in d["jnp"].items()]
    if "it_s" in o:
        L.append(_ompl_row(o, _n_one_run_each(P, o["problems"])))
    L.append(
        f"| NumPy RRT* reference | 1 x {len(n['problems'])} "
        f"| {_n_one_run_each(P, n['problems'])} | {fmt(n['it_s'])} | {fmt(n['it_s'])} "
        f"| {fmt(n['it_s'])} | - | - | - | {fmt(n['time_to_first_s_median'], '{:.4f} s')} "
        f"| {fmt(n['success_rate'], '{:.0%}')} | {fmt(n['cost_over_opt_median'], '{:.3f}')} "
        f"| {fmt(n['maxrss_mb_after'])} |"
    )
    L += [
        "",
        f"Aggregate it/s per core = aggregate / {d['speedup_divisor']:g} "
        f"({d['speedup_divisor_note']}). `speedup_vs_ompl` = that / OMPL's single-thread it/s "
        "(all its problems' iterations over all their solve time). Time to the first solution "
        "for the batched planner = first-solution iteration / per-problem it/s (its problems "
        "advance in lockstep); for OMPL and NumPy the wall time until their first path. "
        "Peak RSS is the process maximum after each phase (OMPL and NumPy ran first). The jnp "
        "timings are the median of the timed runs (each with fresh keys) after a compile run.",
    ]
    busy = [r["cpu_util"] for r in d["jnp"].values() if r.get("cpu_util") is not None]
    if d["machine"]["backend"] == "cpu" and busy and max(busy) < 1.3 and d["speedup_divisor"] > 1:
        L += [
            "",
            f"XLA:CPU ran the planner on about one core (CPU busy <= {max(busy):.2f}), so "
            f"dividing by {d['speedup_divisor']:g} cores charges it for a core it left idle.",
        ]
    return L


def _cost_lines(cost_vs_ompl: dict) -> list[str]:
    return [
        f"- B={B}: median ratio {fmt(cv['median_cost_ratio'], '{:.3f}')}, jnp not worse "
        f"on {cv['jnp_not_worse']}/{len(cv['problems'])}, solved jnp "
        f"{cv['jnp_solved']} / OMPL {cv['ompl_solved']}."
        for B, cv in cost_vs_ompl.items()
    ]


def _costs(d: dict) -> list[str]:
    its, o, n = d["settings"]["cost_checkpoints"], d["ompl"], d["numpy_reference"]
    L = [
        "## Cost at equal iterations",
        "",
        f"Median of cost / exact optimum after the same number of iterations, on the OMPL "
        f"problems ({', '.join(map(str, o.get('problems', [])))}; the jnp rows use those of "
        "them inside the batch) and on the NumPy problems (their own rows). A failure counts as "
        "infinite cost. n: the problems column; one run a problem (for jnp its last timed run).",
        "",
        "| peer | problems | " + " | ".join(f"@{i}" for i in its) + " |",
        "|---|---|" + "---:|" * len(its),
    ]
    if "it_s" in o:
        L.append(f"| OMPL | {o['problems']} | {_cells(o, its)} |")
    for B in d["jnp"]:
        cv = d["cost_vs_ompl"].get(B, {})
        if cv:
            L.append(
                f"| jnp B={B}, the OMPL problems | {cv['problems']} | {_cells(cv['jnp'], its)} |"
            )
    L.append(f"| NumPy ({n['iterations']} it) | {n['problems']} | {_cells(n, its)} |")
    for B, r in d["jnp"].items():
        L.append(f"| jnp B={B}, all its problems | 0..{int(B) - 1} | {_cells(r, its)} |")
    L += [
        "",
        "Cells: median cost / optimum (problems solved / problems). Final cost, jnp / "
        "OMPL on the same problems (median over those both solved; not worse = at most "
        "OMPL's cost, or OMPL failed too):",
        "",
        *_cost_lines(d["cost_vs_ompl"]),
    ]
    return L


def _map_201(m: dict) -> list[str]:
    r, o, P = m["jnp"], m["ompl"], m["problems"]
    L = [
        f"## {m['size']} x {m['size']} maps, {m['iterations']} iterations",
        "",
        f"The fixed maps at {m['size']} x {m['size']} (the paper's planning size): problems "
        f"0..{m['B'] - 1}, one on each of {', '.join(p['map'] for p in P)}; start and goal at "
        f"least {m['size'] // 2} cells apart. RRT* as above but {m['iterations']} iterations, "
        f"max_nodes {m['max_nodes']}. jnp: all {m['B']} at once; OMPL: one after another.",
        "",
        *THROUGHPUT_HEAD,
        _jnp_row("jnp rrt_star", m["B"], r, _n_jnp(P, r)),
    ]
    if "it_s" in o:
        L.append(_ompl_row(o, _n_one_run_each(P, o["problems"])))
        its = m["cost_checkpoints"]
        L += [
            "",
            "| peer | problems | " + " | ".join(f"@{i}" for i in its) + " |",
            "|---|---|" + "---:|" * len(its),
            f"| OMPL | {o['problems']} | {_cells(o, its)} |",
            f"| jnp, the OMPL problems | {m['cost_vs_ompl']['problems']} "
            f"| {_cells(m['cost_vs_ompl']['jnp'], its)} |",
            "",
            "Final cost, jnp / OMPL:",
            "",
            *_cost_lines({str(m["B"]): m["cost_vs_ompl"]}),
        ]
    else:
        L += ["", f"OMPL: not run ({o.get('error')})."]
    return L


def _tree_sizes(c: dict) -> list[str]:
    L = [
        "## Microseconds per iteration against tree size",
        "",
        f"One problem on `{c['map']}` at {c['size']} x {c['size']}, B = {c['B']}. For each n: "
        "a run of 3n/4 and a run of n iterations with the same key (jnp) or seed (OMPL) and "
        "the same record chunks (n/4 iterations each); us/it = the difference of their wall "
        "times / (n/4), i.e. the iterations between 3n/4 and n, with compile, setup and the "
        "early, small-tree iterations cancelled. jnp runs with max_nodes = n + 1, the buffer a "
        "run of n iterations needs: its whole-buffer passes cost what the buffer holds, not "
        f"what the tree has grown to. n: median of {c['reps']} runs of each length (jnp: with "
        "the compilation JAX reports left out, `rgm_jax.timing`). Nodes: tree size at the end "
        "of the two runs. Same prefix: the "
        "shorter run's cost curve is the longer one's start (the window is exactly the last "
        "quarter of the longer run).",
        "",
        "jnp: `index=\"scan\"` (every query scans the buffer); jnp grid: the same runs with "
        "`index=\"grid\"` (the bucket grid, the default; same trees).",
        "",
        "| n | window (iterations) | jnp nodes | jnp us/it | jnp grid us/it | jnp same prefix "
        "| OMPL nodes | OMPL us/it | OMPL same prefix | jnp / OMPL |",
        "|---:|---|---|---:|---:|---|---|---:|---|---:|",
    ]
    for row in c["rows"]:
        j, o = row["jnp"], row["ompl"]
        ok = "us_per_it" in o
        o_nodes = f"{o['nodes'][0]}..{o['nodes'][1]}" if ok else "-"
        L.append(
            f"| {row['n']} | {row['window'][0]}..{row['window'][1]} "
            f"| {j['nodes'][0]}..{j['nodes'][1]} | {fmt(j['us_per_it'], '{:.1f}')} "
            f"| {fmt(row.get('jnp_grid', {}).get('us_per_it'), '{:.1f}')} "
            f"| {'yes' if j['prefix_same'] else 'no'} "
            f"| {o_nodes} "
            f"| {fmt(o.get('us_per_it'), '{:.1f}')} "
            f"| {('yes' if o['prefix_same'] else 'no') if ok else '-'} "
            f"| {fmt(j['us_per_it'] / o['us_per_it'] if ok else None, '{:.2f}x')} |"
        )
    if not all("us_per_it" in row["ompl"] for row in c["rows"]):
        L += ["", f"OMPL: not run ({c['rows'][0]['ompl'].get('error')})."]
    return L


def _hrrt(h: dict, d: dict) -> list[str]:
    its = d["settings"]["cost_checkpoints"]
    rrt, hr = d["jnp"][str(h["B"])], h["hrrt_star"]
    L = [
        "## HRRT* beside RRT*",
        "",
        f"Problems 0..{h['B'] - 1} of the 64 x 64 set, all at once, RRT* settings as above; "
        f"HRRT* samples the heuristic `{h['heuristic']}` (the ground-truth near-optimal "
        f"corridor, {h['heuristic_cells_mean']:.0%} of the map on average) with probability "
        f"{h['heuristic_prob']} ({h['heuristic_mode']}). n: "
        f"{_n_maps(d['problems'], range(h['B']))} maps / {h['B']} problems / "
        f"{len(hr['run_s'])} timed runs each (RRT*: its row above). Computing the "
        f"{h['B']} heuristics took {h['heuristic_s']:.1f} s (not in the rates).",
        "",
        "| algorithm | B | aggregate it/s | aggregate it/s per core | success "
        "| median 1st-solution iteration | median time to 1st solution | "
        + " | ".join(f"cost / opt @{i}" for i in its) + " |",
        "|---|---:|---:|---:|---:|---:|---:|" + "---:|" * len(its),
    ]
    for name, r in (("rrt_star", rrt), ("hrrt_star", hr)):
        L.append(
            f"| {name} | {h['B']} | {fmt(r['it_s_aggregate'])} "
            f"| {fmt(r['it_s_aggregate_per_core'])} | {fmt(r['success_rate'], '{:.0%}')} "
            f"| {fmt(r['first_iter_median'])} | {fmt(r['time_to_first_s_median'], '{:.4f} s')} "
            f"| {_cells(r, its)} |"
        )
    L += [
        "",
        f"HRRT* / RRT*: throughput {fmt(h['throughput_vs_rrt_star'], '{:.2f}x')}, median "
        f"first-solution iteration {fmt(h['first_iter_vs_rrt_star'], '{:.2f}x')}.",
    ]
    return L


def _goal(d: dict) -> list[str]:
    gc = d.get("goal_check")
    if not gc:
        return ["## Goal", "", "Not evaluated in this run (needs B = 64 and OMPL)."]

    def met(ok):
        return "met" if ok else "NOT met"

    L = [
        "## Goals",
        "",
        f"- B = 64: aggregate it/s per core at least {gc['target_speedup']:g}x OMPL's "
        f"single-thread it/s at equal or better cost (moonshot {gc['moonshot_speedup']:g}x). "
        f"Measured: **{gc['speedup']:.3f}x** ({met(gc['speedup_met'])}; moonshot "
        f"{met(gc['moonshot_met'])}); median cost ratio jnp / OMPL on the shared problems "
        f"{fmt(gc['median_cost_ratio_vs_ompl'], '{:.3f}')} ({met(gc['cost_met'])}: equal means "
        f"within {gc['cost_tolerance']:.0%}).",
    ]
    if "map_201" in gc:
        g = gc["map_201"]
        L.append(f"- 201 x 201, 20 000 iterations: at least {g['target_speedup']:g}x OMPL per "
                 f"core. Measured: **{g['speedup']:.3f}x** ({met(g['met'])}).")
    if "tree_size" in gc:
        g = gc["tree_size"]
        L.append(f"- Time per iteration at 16 k nodes at most {g['target_ratio']:g}x the time at "
                 f"1 k (grid index, the curve above): {g['us_per_it_16k']:.1f} against "
                 f"{g['us_per_it_1k']:.1f} us, **{fmt(g['ratio'], '{:.1f}x')}** "
                 f"({met(g['met'])}).")
    return L


def _checks(d: dict) -> list[str]:
    o, n = d["ompl"], d["numpy_reference"]
    L = ["## Checks", ""]
    rows = [(f"jnp B={B}", r) for B, r in d["jnp"].items()]
    if d.get("hrrt_star"):
        rows.append((f"jnp hrrt_star B={d['hrrt_star']['B']}", d["hrrt_star"]["hrrt_star"]))
    if d.get("map_201"):
        rows.append((f"jnp {d['map_201']['size']} x {d['map_201']['size']}", d["map_201"]["jnp"]))
    for label, r in rows:
        L.append(
            f"- {label}: invalid paths (exact check) {len(r['invalid_paths'])}, below the exact "
            f"optimum {len(r['below_optimum'])}, |path length - cost| <= "
            f"{r['path_length_vs_cost_max_err']:.1e}, trees that filled the buffer "
            f"{r['buffer_full']}, mean truncated near sets {r['n_truncated_mean']:.1f}, XLA "
            f"memory plan {r['memory_plan_bytes']}, device memory {r['device_memory']}."
        )
    if "it_s" in o:
        ov = o["python_checker_overhead"]
        L.append(
            f"- OMPL: paths not exactly collision-free {o['paths_not_exactly_free']}, below the "
            f"exact optimum {o['below_optimum']} (motions checked every "
            f"{o['motion_resolution_cells']} cell, so it can cut corners). Its timings include the "
            "Python validity checker and termination callback"
            + (
                f": on the open map OMPL's C++ AllValid checker gives {ov['it_s_cpp_checker']:.0f} "
                f"it/s vs {ov['it_s_python_checker']:.0f} it/s with ours"
                if ov
                else ""
            )
            + "."
        )
    else:
        L.append(f"- OMPL: not run ({o.get('error')}).")
    L.append(
        f"- NumPy reference: {n['iterations']} iterations"
        f"{' (reduced budget)' if n['reduced_budget'] else ''}, below the exact optimum "
        f"{n['below_optimum']}."
    )
    return L


def _eval_config(e: dict, m: dict) -> list[str]:
    """The headline: the evaluation's own configuration (planner_bench/eval_config.py), measured
    on machine ``m``."""
    L = ["## At the evaluation's configuration (the headline)", "",
         f"Measured {m['date_utc']} on {m['cpu_model']}, {m['cpu_affinity']} cores "
         f"(`{m['backend']}` x {m['device_count']}), load average at the end "
         f"{', '.join(f'{x:.2f}' for x in m['load_avg_1_5_15'])}. "
         f"What `rgm-jax eval` runs: {e['problems']} test problems of {e['data']} (round robin "
         f"over {', '.join(e['families'])}) x {e['seeds']} seeds in one call a method, "
         f"{e['iterations']} iterations, {e['max_nodes']} slots, heuristic_prob "
         f"{e['heuristic_prob']}; the model's heuristics from the shipped checkpoint, the "
         "oracle the dataset's ground truth. Rates in problem-iterations made (a run that "
         "stops at 5 % makes fewer; its slot takes the next run), compilation left out; "
         f"per core = over {e['cores']:g} cores. Fallback scans and truncated near sets per "
         "iteration (`PlanResult.n_scans`, `n_truncated`).", "",
         "| runs stop | method | iterations a run made | it/s per core | us per "
         "problem-iteration | scans nearest / near / goal per it | truncated per it | "
         "within 5 % |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for mode, by in e["jnp"].items():
        for name, r in by.items():
            sc = r["fallback_scans_per_it"]
            L.append(f"| {mode} | {name} | {r['iterations_made_per_run']:.0f} | "
                     f"{r['it_per_s_per_core']:.0f} | {r['us_per_it']:.1f} | "
                     f"{sc['nearest']:.3f} / {sc['near_set']:.4f} / {sc['goal']:.4f} | "
                     f"{r['truncated_per_it']:.4f} | {r['within_5pct']:.2f} |")
    o = e["ompl"]
    L += ["", f"OMPL RRTstar, the evaluation's RRT* settings, one run on each of the first "
          f"{o['python_checker']['problems']} problems: {o['python_checker']['it_per_s']:.0f} "
          f"it/s with the project's Python validity checker, {o['cpp_all_valid']['it_per_s']:.0f}"
          " it/s with OMPL's C++ AllValid checker (checks nothing: an upper bound on a C++ grid "
          "checker, which OMPL's Python bindings do not have; its trees are open-map trees).",
          "", "| runs stop | RRT* per core / OMPL (Python checker) | / OMPL (C++ AllValid) |",
          "| --- | --- | --- |"]
    for mode, v in e["rrt_star_per_core_vs_ompl"].items():
        L.append(f"| {mode} | {v['python_checker']:.2f}x | {v['cpp_all_valid']:.2f}x |")
    return L


def _buffers(b: dict) -> list[str]:
    med = b["median_s"]
    return [f"The same {b['iterations']} RRT* iterations on {b['problems']} problems of the "
            f"`{b['map']}` map with " + ", ".join(f"{n} slots {med[n]:.2f} s" for n in med)
            + f" (medians of alternating rounds): 6001 slots cost {b['ratio_6001_vs_2048']:.2f}x "
            f"2048 (goal at most {b['target_ratio']}x: {'met' if b['met'] else 'not met'}); "
            f"first-path iterations the same in all: {b['same_first_iter']}."]


def render_markdown(d: dict) -> str:
    m, st, cfg = d["machine"], d["settings"], d["planner_config"]
    L = [
        "# Planner benchmark: batched jnp RRT* vs OMPL RRTstar vs NumPy RRT*",
        "",
        f"Machine (every table): {m['cpu_model']}, {m['cpu_affinity']} cores available "
        f"({m['cpu_count']} online), {m['platform']}; jax {m['jax_version']} on "
        f"`{m['backend']}` ({m['device_kind']} x {m['device_count']}), ompl "
        f"{m['ompl_version']}; {m['date_utc']}. Load average (1/5/15 min) at start "
        f"{', '.join(f'{x:.2f}' for x in d['load_avg_at_start'])}, at end "
        f"{', '.join(f'{x:.2f}' for x in m['load_avg_1_5_15'])} (other processes share the "
        "cores when these exceed the benchmark's own ~1)."
        + (" **Quick run** (a smoke test: small budgets, few problems)." if d["quick"] else ""),
        "",
    ]
    if d.get("eval_config"):
        L += [*_eval_config(d["eval_config"], d.get("eval_config_machine", m)), ""]
    elif d.get("eval_config_note"):
        L += ["## At the evaluation's configuration", "", d["eval_config_note"], ""]
    if d.get("buffer_sizes"):
        L += [*_buffers(d["buffer_sizes"]), ""]
    L += [
        "## The fixed maps (the earlier headline)",
        "",
        f"Problems: {len(d['problems'])} on {st['map_size']} x {st['map_size']} maps of the "
        f"fixed family (`rgm_jax.data.maps.fixed_maps`, round-robin over "
        f"{', '.join(dict.fromkeys(p['map'] for p in d['problems']))}), start and goal at least "
        f"{st['min_start_goal_dist']:.0f} cells apart; exact optima by visibility graph. "
        f"Every peer: RRT*, {cfg['iterations']} iterations, range {cfg['step']}, goal bias "
        f"{cfg['goal_bias']}, goal radius {cfg['goal_radius']}, rewire factor "
        f"{cfg['rewire_factor']}, radius neighbours (jnp: max_nodes {cfg['max_nodes']}, "
        f"k_near {cfg['k_near']}). B = b runs problems 0..b-1 at once.",
        "",
        *_throughput(d),
        "",
        *_costs(d),
        "",
    ]
    if d.get("hrrt_star"):
        L += [*_hrrt(d["hrrt_star"], d), ""]
    if d.get("map_201"):
        L += [*_map_201(d["map_201"]), ""]
    if d.get("us_per_iteration_vs_tree_size"):
        L += [*_tree_sizes(d["us_per_iteration_vs_tree_size"]), ""]
    L += [
        *_goal(d),
        "",
        *_checks(d),
        "",
        "## On a GPU",
        "",
        d["gpu_note"],
        "",
        f"Total benchmark wall time {d['total_wall_s']:.0f} s.",
        "",
    ]
    return "\n".join(L)
