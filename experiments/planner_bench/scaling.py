"""What the 64 x 64 table does not show: 201 x 201 maps, the cost of an iteration as the tree
grows, and HRRT* beside RRT*.

* ``map_201``: the fixed maps at 201 x 201 (the paper's planning size), a long budget, jnp
  planner and OMPL on the same problems, as one more row beside the 64 x 64 ones.
* ``tree_size_curve``: microseconds per iteration near tree sizes n, for the jnp planner
  (B = 1, ``max_nodes = n + 1``: the buffer a run of n iterations needs; with whole-buffer
  queries, ``index="scan"``, and with the bucket grid) and OMPL. Each size
  times runs of 3n/4 and of n iterations with the same key or seed and the same record chunks,
  and divides the difference of their wall times by n/4: what is left is the cost of the
  iterations from 3n/4 to n, at the tree sizes those reach, with compile and setup cancelled.
* ``hrrt_beside_rrt``: HRRT* with the near-optimal corridor (``geometry.corridor``, the
  ground-truth heuristic) on the batch RRT* ran at: what sampling a heuristic costs per
  iteration, next to what it saves in iterations to the first solution.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from rgm_jax import timing
from rgm_jax.geometry import corridor
from rgm_jax.planner import PlannerConfig, plan_batch

from .peers import bench_jnp, compare_with_ompl, try_ompl
from .problems import bench_problems
from .stats import checkpoints, cores_used, med

SIZE = 201
CORRIDOR_EPS = 0.1  # the heuristic: cells on paths within 10 % of the optimum


def problems_201(seed: int, bar):
    """One problem on each fixed map at 201 x 201 (the row and the curve pick from them)."""
    bar.set_description("201 x 201 problems")
    t = time.perf_counter()
    out = bench_problems(8, seed + 201, SIZE)
    bar.update(1)
    return out, time.perf_counter() - t


def map_201(probs, st: dict, base: PlannerConfig, seed: int, bar) -> dict:
    """jnp planner (problems 0..B-1 at once) and OMPL (one after another) at 201 x 201."""
    names, occ, start, goal, opt = probs
    B = st["problems"]
    cfg = base.replace(iterations=st["iterations"], max_nodes=st["iterations"] + 1,
                       record_every=st["record_every"])
    its_cmp = checkpoints(cfg.iterations, cfg.record_every)
    n_ompl = min(st["n_ompl"], B)
    ompl = try_ompl(n_ompl, bar, names, occ, start, goal, opt, cfg, seed, its_cmp)
    r, res = bench_jnp(B, occ, start, goal, opt, cfg, seed, its_cmp, bar, label="jnp 201",
                       reps=st["reps"])
    cost_vs_ompl = compare_with_ompl(r, res, ompl, opt, cfg, its_cmp)
    return dict(
        size=SIZE, B=B, iterations=cfg.iterations, max_nodes=cfg.max_nodes,
        record_every=cfg.record_every, cost_checkpoints=its_cmp,
        problems=[dict(problem=b, map=names[b], start=start[b], goal=goal[b], opt=opt[b])
                  for b in range(B)],
        jnp=r, ompl=ompl, speedup_vs_ompl=r["speedup_vs_ompl"], cost_vs_ompl=cost_vs_ompl,
    )  # fmt: skip


def _jnp_run_s(occ, start, goal, cfg: PlannerConfig, seed: int, reps: int):
    """Median wall seconds of ``reps`` B = 1 runs, compilation left out, and the last result.
    The first run compiles: what it costs beyond the compile JAX reports is noise the median
    of three outvotes."""
    args = (occ[None], start[None], goal[None], None, jax.random.split(jax.random.key(seed), 1),
            cfg)
    runs = [timing.timed(plan_batch, *args) for _ in range(reps)]
    return med([r[1] for r in runs]), runs[-1][0]


def _ompl_run_s(occ, start, goal, cfg: PlannerConfig, seed: int, reps: int):
    from rgm_jax.planner.ompl_peer import rrt_star_ompl

    runs = [rrt_star_ompl(occ, start, goal, cfg.iterations, cfg.step, cfg.goal_radius,
                          cfg.goal_bias, seed, cfg.record_every, rewire_factor=cfg.rewire_factor,
                          k_nearest=cfg.neighbors == "knn") for _ in range(reps)]
    return med([r["wall_s"] for r in runs]), runs[-1]


def tree_size_curve(probs, st: dict, base: PlannerConfig, seed: int, bar) -> dict:
    """Microseconds per iteration in the window 3n/4..n, per n in ``st["sizes"]``."""
    names, occ, start, goal, _ = probs
    b = names.index(st["map"])
    rows = []
    for n in st["sizes"]:
        hi = base.replace(iterations=n, max_nodes=n + 1, record_every=n // 4, index="scan")
        lo = hi.replace(iterations=3 * n // 4)
        row = dict(n=n, window=[lo.iterations, hi.iterations])
        bar.set_description(f"tree size {n}: jnp")
        (t_lo, r_lo), (t_hi, r_hi) = (_jnp_run_s(occ[b], start[b], goal[b], c, seed, st["reps"])
                                      for c in (lo, hi))
        bar.update(2)
        row["jnp"] = dict(
            run_s=[t_lo, t_hi], us_per_it=1e6 * (t_hi - t_lo) / (n - lo.iterations),
            nodes=[int(r_lo.nodes[0]), int(r_hi.nodes[0])],
            # the shorter run is the longer one's first 3/4 when their curves agree there
            prefix_same=bool(np.array_equal(np.asarray(r_lo.cost_curve[0]),
                                            np.asarray(r_hi.cost_curve[0])[:3])),
        )
        # The same runs with the bucket-grid index (same trees, different cost).
        bar.set_description(f"tree size {n}: jnp grid")
        (g_lo, _), (g_hi, rg) = (_jnp_run_s(occ[b], start[b], goal[b], c.replace(index="grid"),
                                            seed, st["reps"]) for c in (lo, hi))
        row["jnp_grid"] = dict(run_s=[g_lo, g_hi],
                               us_per_it=1e6 * (g_hi - g_lo) / (n - lo.iterations),
                               same_as_scan=bool(np.array_equal(np.asarray(rg.nodes),
                                                                np.asarray(r_hi.nodes))))
        bar.set_description(f"tree size {n}: OMPL")
        try:
            (t_lo, o_lo), (t_hi, o_hi) = (_ompl_run_s(occ[b], start[b], goal[b], c, seed,
                                                      st["reps"]) for c in (lo, hi))
            row["ompl"] = dict(
                run_s=[t_lo, t_hi], us_per_it=1e6 * (t_hi - t_lo) / (n - lo.iterations),
                nodes=[o_lo["nodes"], o_hi["nodes"]],
                prefix_same=bool(np.array_equal(o_lo["cost_curve"], o_hi["cost_curve"][:3])),
            )
        except ImportError as e:
            row["ompl"] = dict(error=str(e))
        bar.update(2)
        rows.append(row)
    return dict(map=st["map"], size=SIZE, problem=dict(start=start[b], goal=goal[b]),
                reps=st["reps"], B=1, rows=rows)


def hrrt_beside_rrt(B, occ, start, goal, opt, base: PlannerConfig, seed, its_cmp, bar,
                    rrt_row: dict) -> dict:
    """HRRT* on problems 0..B-1 with the corridor heuristic, against RRT*'s row at that B."""
    bar.set_description("HRRT*: corridor heuristics")
    t = time.perf_counter()
    heur = np.stack([corridor(occ[b], start[b], goal[b], CORRIDOR_EPS) for b in range(B)])
    heuristic_s = time.perf_counter() - t
    bar.update(1)
    cfg = base.replace(algorithm="hrrt_star")
    r, _ = bench_jnp(B, occ, start, goal, opt, cfg, seed, its_cmp, bar,
                     heur=heur.astype(np.float32), label="jnp hrrt")
    r["it_s_aggregate_per_core"] = r["it_s_aggregate"] / cores_used()[0]
    return dict(
        B=B, heuristic=f"geometry.corridor(eps={CORRIDOR_EPS})", heuristic_s=heuristic_s,
        heuristic_prob=cfg.heuristic_prob, heuristic_mode=cfg.heuristic_mode,
        heuristic_cells_mean=float(heur.reshape(B, -1).mean(axis=1).mean()),
        hrrt_star=r,
        throughput_vs_rrt_star=r["it_s_aggregate"] / rrt_row["it_s_aggregate"],
        first_iter_vs_rrt_star=(r["first_iter_median"] / rrt_row["first_iter_median"]
                                if rrt_row["first_iter_median"] else None),
    )  # fmt: skip
