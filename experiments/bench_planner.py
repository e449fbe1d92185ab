"""Benchmark the batched jnp RRT* against OMPL's RRTstar and a NumPy RRT* on the same problems.

    python experiments/bench_planner.py            # full run: experiments/results/bench.{json,md}
    python experiments/bench_planner.py --quick --out /tmp/bench_quick
    rgm-jax bench planner [--quick] --out DIR      # the same, from a checkout

One run, the same maps (the fixed family of ``rgm_jax.data.fixed_maps``), start/goal pairs
and iteration budget for every peer:

* the jnp planner (``plan_batch``, algorithm ``rrt_star``) at B = 1, 64, 512 problems at once,
  and HRRT* with the near-optimal corridor as its heuristic at B = 64;
* OMPL's RRTstar (``planner.ompl_peer``), single-threaded, on a sample of the problems;
* the plain NumPy RRT* (``planner.reference``) on fewer;
* at 201 x 201, 20 000 iterations: the jnp planner and OMPL on one problem per fixed map;
* microseconds per iteration against tree size (1 k to 32 k nodes), jnp and OMPL.

Reported: iterations per second per problem and in aggregate (and per CPU core used), time to
the first solution, cost at equal iterations, cost against the exact optimum
(``geometry.optimal_cost``), peak memory, and ``speedup_vs_ompl[B]`` =
``(jnp aggregate it/s / cores used) / OMPL it/s``. Writes ``bench.json`` and ``bench.md``.
The parts live in ``experiments/planner_bench/``.

Needs the [bench] extra for OMPL (``pip install -e '.[bench]'``); without it the OMPL rows are
skipped and say so. Only ``jax.devices()`` decides where the planner runs, so the script runs
unchanged on a GPU.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # planner_bench/, also under runpy

from rgm_jax.machine import split_cpu_into_devices

split_cpu_into_devices()  # before jax loads: one XLA CPU device per core, problems sharded

from planner_bench import eval_config, peers, report, scaling  # noqa: E402
from planner_bench.problems import MIN_START_GOAL_FRACTION, bench_problems  # noqa: E402
from planner_bench.stats import checkpoints, cores_used, maxrss_mb  # noqa: E402
from tqdm import tqdm  # noqa: E402

from rgm_jax import machine  # noqa: E402
from rgm_jax.io_utils import to_json  # noqa: E402
from rgm_jax.planner import PlannerConfig  # noqa: E402

MAP_SIZE = 64
DATA = Path(__file__).resolve().parents[1] / "data" / "small_v2_corridor"  # the evaluation's
COST_TOLERANCE = 0.01  # "equal cost": median jnp / OMPL final cost within 1 %

GPU_NOTE = (
    "What a GPU would change: every planner iteration is a handful of whole-buffer passes over "
    "the tree (nearest node, near set, best goal node, and the pointer-doubling cost "
    "recomputation after a rewire) plus small fixed-size collision windows, so its cost is "
    "memory-bound and proportional to B x max_nodes. On this CPU a vmapped batch turns each "
    "pass into one [B, max_nodes] pass run by one XLA thread, and one problem's [max_nodes] "
    "passes already keep that thread busy, so the aggregate rate stays flat in B and the "
    "per-problem rate falls as 1/B. On a GPU the B problems are parallel lanes: an iteration "
    "costs a few kernel launches and reductions whatever B is, so B = 1 is slow "
    "(launch-latency bound, likely below the CPU's rate) while B = 512..4096 should take about "
    "the same time per iteration as B = 1 and the aggregate rate grows nearly linearly with B "
    "until memory bandwidth saturates. OMPL has no such mode: one problem per core. The script "
    "runs unchanged on a GPU: the planner runs wherever `jax.devices()` points "
    "(`JAX_PLATFORMS=cpu` forces the CPU); there `speedup_vs_ompl` is per accelerator instead "
    "of per CPU core, and every B gets 3 timed runs because they are short."
)


def settings(quick: bool) -> dict:
    if quick:
        return dict(
            batch_sizes=(1, 16), iterations=500, max_nodes=512, record_every=100, n_ompl=2,
            n_numpy=2, numpy_iterations=500, hrrt_B=16,
            map_201=dict(problems=2, iterations=1000, record_every=250, n_ompl=2, reps=1),
            tree_sizes=dict(sizes=(256, 1024), map="open", reps=3),
        )  # fmt: skip
    return dict(
        batch_sizes=(1, 64, 512), iterations=2000, max_nodes=2048, record_every=100, n_ompl=8,
        n_numpy=2, numpy_iterations=2000, hrrt_B=64,
        map_201=dict(problems=8, iterations=20000, record_every=500, n_ompl=8, reps=1),
        tree_sizes=dict(sizes=(1024, 4096, 16384, 32768), map="open", reps=3),
    )  # fmt: skip


def _goal_check(speedup: dict, cost_vs_ompl: dict, row_201: dict | None = None,
                tree_sizes: dict | None = None) -> dict | None:
    """The planner issue's goals against this run: B = 64 at least 1x OMPL per core (moonshot
    5x) at equal cost, 201 x 201 at least 2x, and the grid's time per iteration at 16 k nodes
    at most 1.5x its time at 1 k."""
    if "64" not in speedup:
        return None
    out = dict(
        B=64,
        target_speedup=1.0,
        moonshot_speedup=5.0,
        speedup=speedup["64"],
        speedup_met=speedup["64"] >= 1.0,
        moonshot_met=speedup["64"] >= 5.0,
        median_cost_ratio_vs_ompl=cost_vs_ompl["64"]["median_cost_ratio"],
        cost_tolerance=COST_TOLERANCE,
        cost_met=cost_vs_ompl["64"]["median_cost_ratio"] <= 1.0 + COST_TOLERANCE,
    )
    if row_201 and row_201.get("speedup_vs_ompl") is not None:
        out["map_201"] = dict(target_speedup=2.0, speedup=row_201["speedup_vs_ompl"],
                              met=row_201["speedup_vs_ompl"] >= 2.0)
    rows = {r["n"]: r for r in (tree_sizes or {}).get("rows", [])}
    if 1024 in rows and 16384 in rows:
        lo, hi = (rows[n]["jnp_grid"]["us_per_it"] for n in (1024, 16384))
        out["tree_size"] = dict(target_ratio=1.5, us_per_it_1k=lo, us_per_it_16k=hi,
                                ratio=hi / lo if lo > 0 else None,
                                met=bool(lo > 0 and hi / lo <= 1.5))
    return out


def eval_config_parts(data_dir, *, quick: bool, bar=None) -> dict:
    """The evaluation-configuration row and the buffer-size row (``planner_bench.eval_config``);
    without the dataset, a note instead of the first."""
    div, _ = cores_used()
    out = dict(buffer_sizes=eval_config.buffer_row(quick=quick, bar=bar, cores=div))
    from rgm_jax import data

    try:
        data.open(data_dir)
    except FileNotFoundError:
        out["eval_config_note"] = (f"Not measured: no dataset at {data_dir} (build it with "
                                   "`rgm-jax data build --preset small --ground-truth corridor "
                                   f"--out {data_dir}`).")
    else:
        out["eval_config"] = eval_config.eval_config_row(str(data_dir), quick=quick, bar=bar,
                                                         cores=div)
    return out


def run_planner_bench(out_dir, *, quick: bool = False, seed: int = 0,
                      data_dir=DATA) -> dict:
    """Run the benchmark; write ``out_dir/bench.json`` and ``out_dir/bench.md``; return the dict.

    ``quick``: small budgets and few problems (a smoke test of every part). The full run takes
    several minutes on a 2-core CPU.
    """
    t_all = time.perf_counter()
    load_at_start = list(os.getloadavg())
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    st = settings(quick)
    cfg = PlannerConfig(algorithm="rrt_star", iterations=st["iterations"],
                        max_nodes=st["max_nodes"], record_every=st["record_every"])
    its_cmp = checkpoints(cfg.iterations, cfg.record_every)
    n_prob = max(st["batch_sizes"])
    n_ompl, n_numpy = min(st["n_ompl"], n_prob), min(st["n_numpy"], n_prob)
    m201, curve = st["map_201"], st["tree_sizes"]
    n_steps = (1 + (n_ompl + 1) + n_numpy + 3 * len(st["batch_sizes"]) + 4
               + 1 + min(m201["n_ompl"], m201["problems"]) + 1 + 3 + 4 * len(curve["sizes"]))
    bar = tqdm(total=n_steps + eval_config.steps(quick), file=sys.stderr, dynamic_ncols=True)
    headline = eval_config_parts(data_dir, quick=quick, bar=bar)

    bar.set_description("problems and exact optima")
    t = time.perf_counter()
    names, occ, start, goal, opt = bench_problems(n_prob, seed)
    problems_s = time.perf_counter() - t
    bar.update(1)
    rss_start = maxrss_mb()

    # Light peers first, so the process's peak RSS after each phase means something.
    ompl = peers.try_ompl(n_ompl, bar, names, occ, start, goal, opt, cfg, seed, its_cmp)
    ref = peers.bench_numpy(range(n_numpy), names, occ, start, goal, opt, cfg,
                            st["numpy_iterations"], seed, bar)

    div, div_note = cores_used()
    jnp_res, speedup, cost_vs_ompl = {}, {}, {}
    for B in st["batch_sizes"]:
        r, res = peers.bench_jnp(B, occ, start, goal, opt, cfg, seed, its_cmp, bar)
        cv = peers.compare_with_ompl(r, res, ompl, opt, cfg, its_cmp)
        if cv:
            speedup[str(B)], cost_vs_ompl[str(B)] = r["speedup_vs_ompl"], cv
        jnp_res[str(B)] = r
        del res

    hrrt_B = min(st["hrrt_B"], n_prob)
    hrrt = scaling.hrrt_beside_rrt(hrrt_B, occ, start, goal, opt, cfg, seed, its_cmp, bar,
                                   jnp_res[str(hrrt_B)])
    p201, problems_201_s = scaling.problems_201(seed, bar)
    row_201 = scaling.map_201(p201, m201, cfg, seed, bar)
    tree_sizes = scaling.tree_size_curve(p201, curve, cfg, seed, bar)

    bar.set_description("done")
    bar.close()
    out = dict(
        machine=machine.describe(),
        quick=quick,
        seed=seed,
        settings=dict(
            st,
            batch_sizes=list(st["batch_sizes"]),
            cost_checkpoints=its_cmp,
            map_size=MAP_SIZE,
            min_start_goal_dist=MIN_START_GOAL_FRACTION * MAP_SIZE,
        ),
        planner_config={k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
        **headline,
        speedup_divisor=div,
        speedup_divisor_note=div_note,
        speedup_vs_ompl=speedup,
        cost_vs_ompl=cost_vs_ompl,
        goal_check=_goal_check(speedup, cost_vs_ompl, row_201, tree_sizes),
        jnp=jnp_res,
        ompl=ompl,
        numpy_reference=ref,
        hrrt_star=hrrt,
        map_201=row_201,
        us_per_iteration_vs_tree_size=tree_sizes,
        problems=[
            dict(problem=b, map=names[b], start=start[b], goal=goal[b], opt=opt[b])
            for b in range(n_prob)
        ],
        problems_s=problems_s,
        problems_201_s=problems_201_s,
        load_avg_at_start=load_at_start,
        maxrss_mb_after_problems=rss_start,
        gpu_note=GPU_NOTE,
        total_wall_s=time.perf_counter() - t_all,
    )
    out = to_json(out)
    (out_dir / "bench.json").write_text(json.dumps(out, indent=1) + "\n")
    (out_dir / "bench.md").write_text(report.render_markdown(out))
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).parent / "results",
        help="output folder for bench.json and bench.md (default: experiments/results)",
    )
    ap.add_argument("--quick", action="store_true", help="small smoke-test run")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", type=Path, default=DATA,
                    help="the small dataset, for the evaluation-configuration row")
    ap.add_argument("--only-eval-config", action="store_true",
                    help="measure only the evaluation-configuration and buffer-size rows and "
                    "put them into the bench.json already in --out (the other rows kept)")
    a = ap.parse_args(argv)
    if a.only_eval_config:
        return only_eval_config(a.out, a.data, a.quick)
    d = run_planner_bench(a.out, quick=a.quick, seed=a.seed, data_dir=a.data)
    sp = ", ".join(f"B={b}: {v:.3f}x" for b, v in d["speedup_vs_ompl"].items())
    ompl = d["ompl"].get("it_s")
    s201 = d["map_201"]["speedup_vs_ompl"]
    print(
        (f"[{d['machine']['backend']}/{d['machine']['cpu_affinity']} cores] OMPL {ompl:.0f} "
         "it/s; " if ompl else "[no OMPL] ")
        + "jnp aggregate it/s: "
        + ", ".join(f"B={b}: {r['it_s_aggregate']:.0f}" for b, r in d["jnp"].items())
        + f"; speedup_vs_ompl (per core): {sp or 'n/a'}"
        + (f", 201 x 201: {s201:.3f}x" if s201 is not None else "")
        + f"; wrote {a.out}/bench.json, bench.md in {d['total_wall_s']:.0f} s"
    )
    return d


def only_eval_config(out_dir: Path, data_dir: Path, quick: bool) -> dict:
    path = Path(out_dir) / "bench.json"
    if not path.exists():
        raise SystemExit(f"--only-eval-config updates {path}, which does not exist: run the "
                         "whole benchmark first")
    d = json.loads(path.read_text())
    bar = tqdm(total=eval_config.steps(quick), file=sys.stderr, dynamic_ncols=True)
    parts = to_json(dict(eval_config_parts(data_dir, quick=quick, bar=bar),
                         eval_config_machine=machine.describe()))
    bar.close()
    d.pop("eval_config_note", None)
    d |= parts
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(d, indent=1) + "\n")
    tmp.replace(path)
    (Path(out_dir) / "bench.md").write_text(report.render_markdown(d))
    e = d.get("eval_config")
    if e:
        print("RRT* per core / OMPL:", e["rrt_star_per_core_vs_ompl"])
    print("6001 / 2048 slots:", f"{d['buffer_sizes']['ratio_6001_vs_2048']:.2f}x")
    return d


if __name__ == "__main__":
    main()
