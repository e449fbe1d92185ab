"""One measurement per peer on the same problems: the jnp planner, OMPL's RRTstar, NumPy RRT*.

Each returns a dict of rates, costs and checks (``bench.json``'s ``jnp[B]``, ``ompl``,
``numpy_reference``); ``bar`` is the benchmark's tqdm progress bar.
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from rgm_jax.geometry import segments_free_np
from rgm_jax.planner import PlannerConfig, plan_batch, plan_batch_jit
from rgm_jax.planner.reference import rrt_star_numpy

from .stats import (
    below_optimum,
    checkpoints,
    cores_used,
    cost_at,
    device_memory,
    maxrss_mb,
    med,
    ratio,
    summary_at,
)


def _memory_plan(occ, start, goal, heur, keys, opt, cfg: PlannerConfig) -> tuple[float, dict]:
    """Ahead-of-time compile: its seconds and XLA's memory plan (None where not reported)."""
    t = time.perf_counter()
    compiled = plan_batch_jit.lower(
        jnp.asarray(occ),
        jnp.asarray(start, jnp.float32),
        jnp.asarray(goal, jnp.float32),
        None if heur is None else jnp.asarray(heur, jnp.float32),
        keys,
        jnp.asarray(opt, jnp.float32),
        cfg=cfg,
    ).compile()
    compile_s = time.perf_counter() - t
    try:
        ma = compiled.memory_analysis()
        plan = {
            k: int(getattr(ma, k))
            for k in ("argument_size_in_bytes", "output_size_in_bytes", "temp_size_in_bytes")
        }
    except Exception:
        plan = None
    return compile_s, plan


def _path_checks(res, occ, opt) -> dict:
    """The jnp paths re-checked exactly: collisions, length against cost, the optimum."""
    success = np.asarray(res.success)
    cost = np.asarray(res.cost, np.float64)
    paths, plen = np.asarray(res.path, np.float64), np.asarray(res.path_len)
    bad_paths, len_err, below_opt = [], 0.0, []
    for b in np.flatnonzero(success):
        p = paths[b, : plen[b]]
        if not segments_free_np(occ[b], p[:-1], p[1:]).all():
            bad_paths.append(int(b))
        length = float(np.hypot(*np.diff(p, axis=0).T).sum())
        len_err = max(len_err, abs(length - cost[b]))
        if below_optimum(cost[b], opt[b]):
            below_opt.append(dict(problem=int(b), cost=cost[b], opt=opt[b], path_length=length))
    return dict(invalid_paths=bad_paths, path_length_vs_cost_max_err=len_err,
                below_optimum=below_opt)


def bench_jnp(B, occ, start, goal, opt, cfg, seed, its_cmp, bar, heur=None, label="jnp",
              reps=None) -> tuple[dict, object]:
    """Problems ``0..B-1`` at once: compile, one first call, then ``reps`` timed runs with fresh
    keys (None: 3, or 1 when a run is long). ``heur`` ([P, H, W] float) for ``hrrt_*``."""
    occ_b, s_b, g_b, o_b = occ[:B], start[:B], goal[:B], opt[:B]
    h_b = None if heur is None else heur[:B]

    def keys(tag):
        return jax.random.split(jax.random.key(seed * 1_000_003 + tag), B)

    bar.set_description(f"{label} B={B}: compile")
    compile_s, mem_plan = _memory_plan(occ_b, s_b, g_b, h_b, keys(0), o_b, cfg)
    bar.update(1)

    # The public API's first call compiles again (its jit cache is not the AOT one) and runs.
    bar.set_description(f"{label} B={B}: first call")
    t = time.perf_counter()
    jax.block_until_ready(plan_batch(occ_b, s_b, g_b, h_b, keys=keys(1), config=cfg,
                                     opt_cost_B=o_b))
    first_call_s = time.perf_counter() - t
    bar.update(1)

    # Median of 3 unless a run is long (CPU, big B).
    if reps is None:
        reps = 3 if (B <= 64 or first_call_s < 20.0) else 1
    run_s, cpu_s, res = [], [], None
    for rep in range(reps):
        bar.set_description(f"{label} B={B}: run {rep + 1}/{reps}")
        c0, t = time.process_time(), time.perf_counter()
        res = plan_batch(occ_b, s_b, g_b, h_b, keys=keys(2 + rep), config=cfg, opt_cost_B=o_b)
        jax.block_until_ready(res)
        run_s.append(time.perf_counter() - t)
        cpu_s.append(time.process_time() - c0)
    bar.update(1)
    wall = med(run_s)
    ips = cfg.iterations / wall

    # Costs and checks from the last timed run.
    success = np.asarray(res.success)
    cost = np.asarray(res.cost, np.float64)
    first_iter = np.asarray(res.first_iter)
    nodes = np.asarray(res.nodes)
    r = ratio(cost, o_b)
    fi = first_iter[first_iter > 0]
    return dict(
        B=B,
        algorithm=cfg.algorithm,
        compile_s=compile_s,
        first_call_s=first_call_s,
        run_s=run_s,
        run_s_median=wall,
        cpu_s_median=med(cpu_s),
        cpu_util=med(cpu_s) / wall,
        it_s_per_problem=ips,
        it_s_aggregate=B * ips,
        success_rate=float(success.mean()),
        cost_over_opt_median=med(r),
        cost_over_opt_mean_solved=float(r[success].mean()) if success.any() else None,
        first_iter_median=med(fi),
        time_to_first_s_median=med(fi) / ips if fi.size else None,
        **summary_at(cost_at(res.cost_curve, its_cmp, cfg.record_every), o_b, its_cmp),
        nodes_max=int(nodes.max()),
        buffer_full=int((nodes >= cfg.max_nodes).sum()),
        n_truncated_mean=float(np.asarray(res.n_truncated).mean()),
        n_checks_mean=float(np.asarray(res.n_checks).mean()),
        **_path_checks(res, occ_b, o_b),
        memory_plan_bytes=mem_plan,
        tree_bytes=B * cfg.max_nodes * 6 * 4,
        maxrss_mb_after=maxrss_mb(),
        device_memory=device_memory(),
    ), res


def compare_with_ompl(r: dict, res, ompl: dict, opt, cfg: PlannerConfig, its_cmp) -> dict:
    """Set ``r``'s per-core rate and speedup against ``ompl``; return the cost comparison on
    the OMPL problems inside the batch (empty without OMPL)."""
    r["it_s_aggregate_per_core"] = r["it_s_aggregate"] / cores_used()[0]
    r["speedup_vs_ompl"] = r["it_s_aggregate_per_core"] / ompl["it_s"] if "it_s" in ompl else None
    if "it_s" not in ompl:
        return {}
    shared = [b for b in ompl["problems"] if b < r["B"]]
    mine = np.asarray(res.cost, np.float64)[shared]
    theirs = np.array([ompl["runs"][i]["cost"] for i in range(len(shared))])
    both = np.isfinite(mine) & np.isfinite(theirs)
    at = cost_at(np.asarray(res.cost_curve, np.float64)[shared], its_cmp, cfg.record_every)
    return dict(
        problems=shared,
        jnp=summary_at(at, opt[shared], its_cmp),
        median_cost_ratio=med(mine[both] / theirs[both]),
        # not worse: at most OMPL's cost (+1e-9), or both failed
        jnp_not_worse=int(((mine <= theirs + 1e-9) | ~np.isfinite(theirs)).sum()),
        jnp_solved=int(np.isfinite(mine).sum()),
        ompl_solved=int(np.isfinite(theirs).sum()),
    )


def try_ompl(n: int, bar, *args) -> dict:
    """``bench_ompl(range(n), *args)``, or ``{"error": why}`` where OMPL is not installed."""
    try:
        return bench_ompl(range(n), *args, bar)
    except ImportError as e:
        bar.update(n + 1)
        return dict(error=str(e))


def _ompl_run(occ, start, goal, cfg: PlannerConfig, seed: int, **kw) -> dict:
    from rgm_jax.planner.ompl_peer import rrt_star_ompl

    return rrt_star_ompl(occ, start, goal, cfg.iterations, cfg.step, cfg.goal_radius,
                         cfg.goal_bias, seed, cfg.record_every, rewire_factor=cfg.rewire_factor,
                         k_nearest=cfg.neighbors == "knn", **kw)


def _checker_overhead(names, occ, start, goal, cfg, seed, bar) -> dict | None:
    """The price of the Python validity checker: the same open-map problem with OMPL's C++
    AllValidStateValidityChecker (exact there: the bounds are the map) and with ours."""
    open_b = next((b for b in range(len(names)) if names[b] == "open"), None)
    if open_b is None:
        return None
    bar.set_description("OMPL C++ checker")
    args = (occ[open_b], start[open_b], goal[open_b], cfg, seed)
    cpp, py = _ompl_run(*args, all_valid=True), _ompl_run(*args)
    return dict(
        problem=open_b,
        it_s_cpp_checker=cfg.iterations / cpp["wall_s"],
        it_s_python_checker=cfg.iterations / py["wall_s"],
        same_cost=bool(abs(cpp["cost"] - py["cost"]) < 1e-9),
    )


def bench_ompl(idx, names, occ, start, goal, opt, cfg, seed, its_cmp, bar) -> dict:
    """OMPL's RRTstar, one problem after another on one thread, one run each."""
    from rgm_jax.planner.ompl_peer import MOTION_RESOLUTION_CELLS

    runs = []
    for b in idx:
        bar.set_description(f"OMPL problem {b}")
        r = _ompl_run(occ[b], start[b], goal[b], cfg, seed + b)
        exact_ok = bool(
            r["success"] and segments_free_np(occ[b], r["path"][:-1], r["path"][1:]).all()
        )
        runs.append(dict(
            problem=b, map=names[b], cost=r["cost"], cost_raw=r["cost_raw"], opt=opt[b],
            hop_free=r["hop_free"], path_exactly_free=exact_ok, first_iter=r["first_iter"],
            first_wall_s=r["first_wall_s"], wall_s=r["wall_s"], cpu_s=r["cpu_s"],
            nodes=r["nodes"], motions_checked=r["motions_checked"],
            cost_at=cost_at(r["cost_curve"], its_cmp, cfg.record_every),
        ))  # fmt: skip
        bar.update(1)
    overhead = _checker_overhead(names, occ, start, goal, cfg, seed, bar)
    bar.update(1)
    wall = np.array([r["wall_s"] for r in runs])
    cost = np.array([r["cost"] for r in runs])
    o = opt[list(idx)]
    fw = np.array([r["first_wall_s"] for r in runs], np.float64)
    fi = np.array([r["first_iter"] for r in runs])
    return dict(
        problems=list(idx),
        motion_resolution_cells=MOTION_RESOLUTION_CELLS,
        it_s=len(runs) * cfg.iterations / wall.sum(),
        it_s_median=med(cfg.iterations / wall),
        cpu_util=float(sum(r["cpu_s"] for r in runs) / wall.sum()),
        success_rate=float(np.isfinite(cost).mean()),
        cost_over_opt_median=med(ratio(cost, o)),
        first_iter_median=med(fi[fi > 0]),
        time_to_first_s_median=med(fw[np.isfinite(fw)]),
        **summary_at(np.stack([r["cost_at"] for r in runs]), o, its_cmp),
        paths_not_exactly_free=[
            r["problem"] for r in runs if r["cost"] < math.inf and not r["path_exactly_free"]
        ],
        below_optimum=[r["problem"] for r in runs if below_optimum(r["cost"], r["opt"])],
        python_checker_overhead=overhead,
        maxrss_mb_after=maxrss_mb(),
        runs=runs,
    )


def bench_numpy(idx, names, occ, start, goal, opt, cfg, its, seed, bar) -> dict:
    """The NumPy RRT* reference for ``its`` iterations, one run a problem."""
    runs = []
    its_cmp = checkpoints(its, cfg.record_every)
    for b in idx:
        bar.set_description(f"NumPy problem {b}")
        r = rrt_star_numpy(occ[b], start[b], goal[b], its, cfg.step, cfg.goal_radius,
                           cfg.goal_bias, cfg.rewire_factor, seed + b,
                           record_every=cfg.record_every, max_nodes=cfg.max_nodes)
        runs.append(dict(
            problem=b, map=names[b], cost=r["cost"], opt=opt[b], first_iter=r["first_iter"],
            first_wall_s=r["first_wall_s"], wall_s=r["wall_s"], nodes=r["nodes"],
            cost_at=cost_at(r["cost_curve"], its_cmp, cfg.record_every),
        ))  # fmt: skip
        bar.update(1)
    wall = np.array([r["wall_s"] for r in runs])
    cost = np.array([r["cost"] for r in runs])
    o = opt[list(idx)]
    fw = np.array([r["first_wall_s"] for r in runs], np.float64)
    return dict(
        problems=list(idx),
        iterations=its,
        reduced_budget=its < cfg.iterations,
        it_s=len(runs) * its / wall.sum(),
        success_rate=float(np.isfinite(cost).mean()),
        cost_over_opt_median=med(ratio(cost, o)),
        time_to_first_s_median=med(fw[np.isfinite(fw)]),
        **summary_at(np.stack([r["cost_at"] for r in runs]), o, its_cmp),
        below_optimum=[r["problem"] for r in runs if below_optimum(r["cost"], r["opt"])],
        maxrss_mb_after=maxrss_mb(),
        runs=runs,
    )
