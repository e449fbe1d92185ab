"""Planner benchmark: the batched jnp RRT* against OMPL's RRTstar and a NumPy RRT*, side by side.

One run, the same maps, start/goal pairs and iteration budget for every peer:

* the jnp planner (``plan_batch``, algorithm ``rrt_star``) at B = 1, 64, 512 problems at once;
* OMPL's RRTstar (``planner.ompl_peer``), single-threaded, on a sample of the problems;
* the plain NumPy RRT* (``planner.reference``) on fewer.

Reported: iterations per second per problem and in aggregate (and per CPU core used), time to
the first solution, cost at equal iterations, cost against the exact optimum
(``geometry.optimal_cost``), peak memory, and ``speedup_vs_ompl[B]`` =
``(jnp aggregate it/s / cores used) / OMPL it/s``. Writes ``bench.json`` and ``bench.md``.

Only ``jax.devices()`` decides where the planner runs, so the script runs unchanged on a GPU.
The map generators here are small stand-ins that a data module will replace.
"""

from __future__ import annotations

import json
import math
import os
import resource
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import scipy.ndimage
from tqdm import tqdm

from rgm_jax import machine
from rgm_jax.geometry import optimal_cost, segments_free_np
from rgm_jax.io_utils import to_json
from rgm_jax.planner import PlannerConfig, plan_batch, plan_batch_jit
from rgm_jax.planner.reference import rrt_star_numpy

MAP_SIZE = 64
MIN_START_GOAL_DIST = 0.5 * MAP_SIZE  # cells, Euclidean
COST_TOLERANCE = 0.01  # "equal cost": median jnp / OMPL final cost within 1 %


# ---------------------------------------------------------------------------------------------
# maps (deterministic numpy generators) and problems
# ---------------------------------------------------------------------------------------------


def map_open(H: int, W: int) -> np.ndarray:
    return np.zeros((H, W), bool)


def map_wall_gap(H: int, W: int) -> np.ndarray:
    """A 4-cell-thick vertical wall with one 6-cell gap near the top."""
    occ = np.zeros((H, W), bool)
    occ[:, W // 2 - 2 : W // 2 + 2] = True
    occ[H // 8 : H // 8 + 6, W // 2 - 2 : W // 2 + 2] = False
    return occ


def map_bug_trap(H: int, W: int) -> np.ndarray:
    """A cup open to the left (away from the goal side); starts sit inside it."""
    occ = np.zeros((H, W), bool)
    r0, r1, c0, c1, t = H // 4, 3 * H // 4, W // 4, 5 * W // 8, 2
    occ[r0 : r0 + t, c0:c1] = True  # top
    occ[r1 - t : r1, c0:c1] = True  # bottom
    occ[r0:r1, c1 - t : c1] = True  # closed side, facing the goal
    occ[r0 : r0 + 8, c0 : c0 + t] = True  # lips of the opening
    occ[r1 - 8 : r1, c0 : c0 + t] = True
    return occ


def map_narrow_passage(H: int, W: int) -> np.ndarray:
    """A 6-cell-thick wall with a single 2-cell-wide passage through it."""
    occ = np.zeros((H, W), bool)
    occ[:, W // 2 - 3 : W // 2 + 3] = True
    occ[H // 2 + 6 : H // 2 + 8, W // 2 - 3 : W // 2 + 3] = False
    return occ


def map_two_walls(H: int, W: int) -> np.ndarray:
    """Two staggered walls with gaps at opposite ends: an S-shaped route."""
    occ = np.zeros((H, W), bool)
    occ[: 3 * H // 4, W // 3 : W // 3 + 3] = True
    occ[H // 4 :, 2 * W // 3 : 2 * W // 3 + 3] = True
    return occ


def map_forest(H: int, W: int, density: float, seed: int) -> np.ndarray:
    """Random axis-aligned blocks (2..8 cells a side) until ``density`` of the map is blocked."""
    rng = np.random.default_rng(seed)
    occ = np.zeros((H, W), bool)
    while occ.mean() < density:
        h, w = rng.integers(2, 9, size=2)
        r, c = rng.integers(0, H - h + 1), rng.integers(0, W - w + 1)
        occ[r : r + h, c : c + w] = True
    return occ


def bench_maps(H: int = MAP_SIZE, W: int = MAP_SIZE) -> list[tuple[str, np.ndarray]]:
    """The fixed map set, most informative first (problem b uses map b % len(maps))."""
    return [
        ("wall_gap", map_wall_gap(H, W)),
        ("bug_trap", map_bug_trap(H, W)),
        ("narrow_passage", map_narrow_passage(H, W)),
        ("forest_20", map_forest(H, W, 0.20, seed=1)),
        ("two_walls", map_two_walls(H, W)),
        ("forest_30", map_forest(H, W, 0.30, seed=2)),
        ("open", map_open(H, W)),
        ("forest_10", map_forest(H, W, 0.10, seed=3)),
    ]


def _region(name: str, H: int, W: int, which: str) -> np.ndarray | None:
    """Start/goal regions where the map needs them (bug trap: start inside the cup)."""
    if name != "bug_trap":
        return None
    m = np.zeros((H, W), bool)
    if which == "start":
        m[H // 4 + 4 : 3 * H // 4 - 4, W // 4 + 4 : 5 * W // 8 - 4] = True
    else:
        m[:, 7 * W // 8 :] = True
    return m


def _pairs(name: str, occ: np.ndarray, n: int, rng: np.random.Generator):
    """``n`` start/goal pairs in free cells of one 8-connected component, far apart, solvable."""
    H, W = occ.shape
    labels, _ = scipy.ndimage.label(~occ, structure=np.ones((3, 3)))
    regions = {w: _region(name, H, W, w) for w in ("start", "goal")}
    out = []
    for _ in range(200 * n):
        if len(out) == n:
            break
        pts = []
        for w in ("start", "goal"):
            ok = ~occ if regions[w] is None else ~occ & regions[w]
            cells = np.argwhere(ok)
            r, c = cells[rng.integers(len(cells))]
            pts.append(np.array([c, r], np.float64) + rng.uniform(0.1, 0.9, size=2))
        s, g = pts
        if np.hypot(*(g - s)) < MIN_START_GOAL_DIST:
            continue
        if labels[int(s[1]), int(s[0])] != labels[int(g[1]), int(g[0])]:
            continue
        cost, _ = optimal_cost(occ, s, g)
        if math.isfinite(cost):
            out.append((s, g, cost))
    if len(out) < n:
        raise RuntimeError(f"map {name}: found only {len(out)} of {n} start/goal pairs")
    return out


def bench_problems(n_problems: int, seed: int = 0):
    """``n_problems`` problems, round-robin over ``bench_maps``: (names, occ, start, goal, opt)."""
    maps = bench_maps()
    per_map = -(-n_problems // len(maps))
    rng = np.random.default_rng(seed)
    pairs = [_pairs(name, occ, per_map, rng) for name, occ in maps]
    names, occs, starts, goals, opts = [], [], [], [], []
    for b in range(n_problems):
        m = b % len(maps)
        s, g, c = pairs[m][b // len(maps)]
        names.append(maps[m][0])
        occs.append(maps[m][1])
        starts.append(s)
        goals.append(g)
        opts.append(c)
    return names, np.stack(occs), np.stack(starts), np.stack(goals), np.asarray(opts)


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _device_memory() -> dict | None:
    try:
        st = jax.devices()[0].memory_stats()
    except Exception:
        return None
    if not st:
        return None
    keep = ("peak_bytes_in_use", "bytes_in_use", "bytes_limit")
    return {k: int(st[k]) for k in keep if k in st}


def _med(x) -> float:
    x = np.asarray(x, np.float64)
    return float(np.median(x)) if x.size else math.nan


def _ratio(cost, opt) -> np.ndarray:
    return np.asarray(cost, np.float64) / np.asarray(opt, np.float64)


def _checkpoints(iterations: int, record_every: int) -> list[int]:
    """Iteration counts at which costs are compared: a quarter, half and all of the budget."""
    pts = sorted(
        {max(record_every, (iterations * f) // 4 // record_every * record_every) for f in (1, 2, 4)}
    )
    return pts


def _at(curve, its: list[int], record_every: int) -> np.ndarray:
    """``curve[..., k]`` is the best cost after ``(k + 1) * record_every`` iterations."""
    curve = np.asarray(curve, np.float64)
    return np.stack([curve[..., i // record_every - 1] for i in its], axis=-1)


def _summary_at(at_PxK: np.ndarray, opt_P: np.ndarray, its: list[int]) -> dict:
    """Median cost / optimum (failures count as inf) and problems solved, per checkpoint."""
    at = np.asarray(at_PxK, np.float64).reshape(len(opt_P), len(its))
    r = at / np.asarray(opt_P, np.float64)[:, None]
    return dict(
        cost_over_opt_at=dict(zip(map(str, its), np.median(r, axis=0), strict=True)),
        solved_at=dict(zip(map(str, its), np.isfinite(r).sum(axis=0), strict=True)),
        n=len(opt_P),
    )


def cores_used() -> tuple[float, str]:
    """What the aggregate rate is divided by for ``speedup_vs_ompl``, and why."""
    n_dev = jax.local_device_count()
    if jax.default_backend() == "cpu":
        n = len(os.sched_getaffinity(0))
        return n, (
            f"all CPU cores available to the process (sched_getaffinity = {n}); plan_batch "
            f"shards the problems over the {n_dev} XLA CPU device(s), whose thread pools "
            "share those cores"
        )
    return 1.0, (
        f"one {jax.default_backend()} device ({jax.devices()[0].device_kind}): the "
        "rate is per accelerator, not per CPU core"
    )


# ---------------------------------------------------------------------------------------------
# the three peers
# ---------------------------------------------------------------------------------------------


def _bench_jnp(B, occ, start, goal, opt, cfg, seed, its_cmp, bar) -> tuple[dict, object]:
    occ_b, s_b, g_b, o_b = occ[:B], start[:B], goal[:B], opt[:B]

    def keys(tag):
        return jax.random.split(jax.random.key(seed * 1_000_003 + tag), B)

    # 1. Ahead-of-time compile: the compile time itself and XLA's memory plan.
    bar.set_description(f"jnp B={B}: compile")
    t = time.perf_counter()
    compiled = plan_batch_jit.lower(
        jnp.asarray(occ_b),
        jnp.asarray(s_b, jnp.float32),
        jnp.asarray(g_b, jnp.float32),
        None,
        keys(0),
        jnp.asarray(o_b, jnp.float32),
        cfg=cfg,
    ).compile()
    compile_s = time.perf_counter() - t
    mem_plan = None
    try:
        ma = compiled.memory_analysis()
        mem_plan = {
            k: int(getattr(ma, k))
            for k in ("argument_size_in_bytes", "output_size_in_bytes", "temp_size_in_bytes")
        }
    except Exception:
        pass
    del compiled
    bar.update(1)

    # 2. First call through the public API: compiles (jit cache) and runs.
    bar.set_description(f"jnp B={B}: first call")
    t = time.perf_counter()
    jax.block_until_ready(plan_batch(occ_b, s_b, g_b, keys=keys(1), config=cfg, opt_cost_B=o_b))
    first_call_s = time.perf_counter() - t
    bar.update(1)

    # 3. Timed runs, each with different keys. Median of 3 unless a run is long (CPU, big B).
    reps = 3 if (B <= 64 or first_call_s < 20.0) else 1
    run_s, cpu_s, res = [], [], None
    for rep in range(reps):
        bar.set_description(f"jnp B={B}: run {rep + 1}/{reps}")
        c0, t = time.process_time(), time.perf_counter()
        res = plan_batch(occ_b, s_b, g_b, keys=keys(2 + rep), config=cfg, opt_cost_B=o_b)
        jax.block_until_ready(res)
        run_s.append(time.perf_counter() - t)
        cpu_s.append(time.process_time() - c0)
    bar.update(1)
    wall = _med(run_s)
    its = cfg.iterations
    ips = its / wall

    # Costs and checks from the last timed run.
    success = np.asarray(res.success)
    cost = np.asarray(res.cost, np.float64)
    first_iter = np.asarray(res.first_iter)
    curve = np.asarray(res.cost_curve, np.float64)
    nodes = np.asarray(res.nodes)
    paths, plen = np.asarray(res.path, np.float64), np.asarray(res.path_len)
    bad_paths, len_err, below_opt = [], 0.0, []
    for b in range(B):
        if not success[b]:
            continue
        p = paths[b, : plen[b]]
        if not segments_free_np(occ_b[b], p[:-1], p[1:]).all():
            bad_paths.append(b)
        length = float(np.hypot(*np.diff(p, axis=0).T).sum())
        len_err = max(len_err, abs(length - cost[b]))
        if cost[b] < o_b[b] * (1 - 1e-6) - 1e-4:
            below_opt.append(dict(problem=b, cost=cost[b], opt=o_b[b], path_length=length))
    ratio = _ratio(cost, o_b)
    fi = first_iter[first_iter > 0]
    return dict(
        B=B,
        compile_s=compile_s,
        first_call_s=first_call_s,
        run_s=run_s,
        run_s_median=wall,
        cpu_s_median=_med(cpu_s),
        cpu_util=_med(cpu_s) / wall,
        it_s_per_problem=ips,
        it_s_aggregate=B * ips,
        success_rate=float(success.mean()),
        cost_over_opt_median=_med(ratio),
        cost_over_opt_mean_solved=float(ratio[success].mean()) if success.any() else None,
        first_iter_median=_med(fi),
        time_to_first_s_median=_med(fi) / ips if fi.size else None,
        **_summary_at(_at(curve, its_cmp, cfg.record_every), o_b, its_cmp),
        nodes_max=int(nodes.max()),
        buffer_full=int((nodes >= cfg.max_nodes).sum()),
        n_truncated_mean=float(np.asarray(res.n_truncated).mean()),
        n_checks_mean=float(np.asarray(res.n_checks).mean()),
        invalid_paths=bad_paths,
        path_length_vs_cost_max_err=len_err,
        below_optimum=below_opt,
        memory_plan_bytes=mem_plan,
        tree_bytes=B * cfg.max_nodes * 6 * 4,
        maxrss_mb_after=_maxrss_mb(),
        device_memory=_device_memory(),
    ), res


def _bench_ompl(idx, names, occ, start, goal, opt, cfg, seed, its_cmp, bar) -> dict:
    from rgm_jax.planner.ompl_peer import MOTION_RESOLUTION_CELLS, rrt_star_ompl

    runs = []
    for b in idx:
        bar.set_description(f"OMPL problem {b}")
        r = rrt_star_ompl(
            occ[b],
            start[b],
            goal[b],
            cfg.iterations,
            cfg.step,
            cfg.goal_radius,
            cfg.goal_bias,
            seed + b,
            cfg.record_every,
            rewire_factor=cfg.rewire_factor,
            k_nearest=cfg.neighbors == "knn",
        )
        exact_ok = bool(
            r["success"] and segments_free_np(occ[b], r["path"][:-1], r["path"][1:]).all()
        )
        runs.append(
            dict(
                problem=b,
                map=names[b],
                cost=r["cost"],
                cost_raw=r["cost_raw"],
                opt=opt[b],
                hop_free=r["hop_free"],
                path_exactly_free=exact_ok,
                first_iter=r["first_iter"],
                first_wall_s=r["first_wall_s"],
                wall_s=r["wall_s"],
                cpu_s=r["cpu_s"],
                nodes=r["nodes"],
                motions_checked=r["motions_checked"],
                cost_at=_at(r["cost_curve"], its_cmp, cfg.record_every),
            )
        )
        bar.update(1)
    wall = np.array([r["wall_s"] for r in runs])
    cost = np.array([r["cost"] for r in runs])
    o = opt[list(idx)]
    # The price of the Python validity checker: the same open-map problem with OMPL's C++
    # AllValidStateValidityChecker (exact there: the bounds are the map) and with ours.
    overhead = None
    open_b = next((b for b in range(len(names)) if names[b] == "open"), None)
    if open_b is not None:
        bar.set_description("OMPL C++ checker")
        kw = dict(rewire_factor=cfg.rewire_factor, k_nearest=cfg.neighbors == "knn")
        args = (
            occ[open_b],
            start[open_b],
            goal[open_b],
            cfg.iterations,
            cfg.step,
            cfg.goal_radius,
            cfg.goal_bias,
            seed,
            cfg.record_every,
        )
        cpp = rrt_star_ompl(*args, all_valid=True, **kw)
        py = rrt_star_ompl(*args, **kw)
        overhead = dict(
            problem=open_b,
            it_s_cpp_checker=cfg.iterations / cpp["wall_s"],
            it_s_python_checker=cfg.iterations / py["wall_s"],
            same_cost=bool(abs(cpp["cost"] - py["cost"]) < 1e-9),
        )
    bar.update(1)
    fw = np.array([r["first_wall_s"] for r in runs], np.float64)
    fi = np.array([r["first_iter"] for r in runs])
    return dict(
        problems=list(idx),
        motion_resolution_cells=MOTION_RESOLUTION_CELLS,
        it_s=len(runs) * cfg.iterations / wall.sum(),
        it_s_median=_med(cfg.iterations / wall),
        cpu_util=float(sum(r["cpu_s"] for r in runs) / wall.sum()),
        success_rate=float(np.isfinite(cost).mean()),
        cost_over_opt_median=_med(_ratio(cost, o)),
        first_iter_median=_med(fi[fi > 0]),
        time_to_first_s_median=_med(fw[np.isfinite(fw)]),
        **_summary_at(np.stack([r["cost_at"] for r in runs]), o, its_cmp),
        paths_not_exactly_free=[
            r["problem"] for r in runs if r["cost"] < math.inf and not r["path_exactly_free"]
        ],
        below_optimum=[r["problem"] for r in runs if r["cost"] < r["opt"] * (1 - 1e-6) - 1e-4],
        python_checker_overhead=overhead,
        maxrss_mb_after=_maxrss_mb(),
        runs=runs,
    )


def _bench_numpy(idx, names, occ, start, goal, opt, cfg, its, seed, bar) -> dict:
    runs = []
    its_cmp = _checkpoints(its, cfg.record_every)
    for b in idx:
        bar.set_description(f"NumPy problem {b}")
        r = rrt_star_numpy(
            occ[b],
            start[b],
            goal[b],
            its,
            cfg.step,
            cfg.goal_radius,
            cfg.goal_bias,
            cfg.rewire_factor,
            seed + b,
            record_every=cfg.record_every,
            max_nodes=cfg.max_nodes,
        )
        runs.append(
            dict(
                problem=b,
                map=names[b],
                cost=r["cost"],
                opt=opt[b],
                first_iter=r["first_iter"],
                first_wall_s=r["first_wall_s"],
                wall_s=r["wall_s"],
                nodes=r["nodes"],
                cost_at=_at(r["cost_curve"], its_cmp, cfg.record_every),
            )
        )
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
        cost_over_opt_median=_med(_ratio(cost, o)),
        time_to_first_s_median=_med(fw[np.isfinite(fw)]),
        **_summary_at(np.stack([r["cost_at"] for r in runs]), o, its_cmp),
        below_optimum=[r["problem"] for r in runs if r["cost"] < r["opt"] * (1 - 1e-6) - 1e-4],
        maxrss_mb_after=_maxrss_mb(),
        runs=runs,
    )


# ---------------------------------------------------------------------------------------------
# the benchmark
# ---------------------------------------------------------------------------------------------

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


def _settings(quick: bool) -> dict:
    if quick:
        return dict(
            batch_sizes=(1, 16),
            iterations=500,
            max_nodes=512,
            record_every=100,
            n_ompl=2,
            n_numpy=2,
            numpy_iterations=500,
        )
    return dict(
        batch_sizes=(1, 64, 512),
        iterations=2000,
        max_nodes=2048,
        record_every=100,
        n_ompl=8,
        n_numpy=2,
        numpy_iterations=2000,
    )


def run_planner_bench(out_dir, *, quick: bool = False, seed: int = 0) -> dict:
    """Run the benchmark; write ``out_dir/bench.json`` and ``out_dir/bench.md``; return the dict.

    ``quick``: B in (1, 16), 500 iterations, 2 OMPL and 2 NumPy problems (a smoke test). The full
    run (B in (1, 64, 512), 2000 iterations, max_nodes 2048, 8 OMPL and 2 NumPy problems) takes a
    few minutes on a 2-core CPU.
    """
    t_all = time.perf_counter()
    load_at_start = list(os.getloadavg())
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    st = _settings(quick)
    cfg = PlannerConfig(
        algorithm="rrt_star",
        iterations=st["iterations"],
        max_nodes=st["max_nodes"],
        record_every=st["record_every"],
    )
    its_cmp = _checkpoints(cfg.iterations, cfg.record_every)
    n_prob = max(st["batch_sizes"])
    n_ompl, n_numpy = min(st["n_ompl"], n_prob), min(st["n_numpy"], n_prob)
    n_steps = 1 + (n_ompl + 1) + n_numpy + 3 * len(st["batch_sizes"])
    bar = tqdm(total=n_steps, file=sys.stderr, dynamic_ncols=True)

    bar.set_description("problems and exact optima")
    t = time.perf_counter()
    names, occ, start, goal, opt = bench_problems(n_prob, seed)
    problems_s = time.perf_counter() - t
    bar.update(1)
    rss_start = _maxrss_mb()

    # Light peers first, so the process's peak RSS after each phase means something.
    try:
        ompl = _bench_ompl(range(n_ompl), names, occ, start, goal, opt, cfg, seed, its_cmp, bar)
    except ImportError as e:
        ompl = dict(error=str(e))
        bar.update(n_ompl + 1)
    ref = _bench_numpy(
        range(n_numpy), names, occ, start, goal, opt, cfg, st["numpy_iterations"], seed, bar
    )

    div, div_note = cores_used()
    jnp_res, speedup, cost_vs_ompl = {}, {}, {}
    for B in st["batch_sizes"]:
        r, res = _bench_jnp(B, occ, start, goal, opt, cfg, seed, its_cmp, bar)
        r["it_s_aggregate_per_core"] = r["it_s_aggregate"] / div
        if "it_s" in ompl:
            speedup[str(B)] = r["it_s_aggregate_per_core"] / ompl["it_s"]
            shared = [b for b in ompl["problems"] if b < B]
            mine = np.asarray(res.cost, np.float64)[shared]
            theirs = np.array([ompl["runs"][i]["cost"] for i in range(len(shared))])
            both = np.isfinite(mine) & np.isfinite(theirs)
            at = _at(np.asarray(res.cost_curve, np.float64)[shared], its_cmp, cfg.record_every)
            cost_vs_ompl[str(B)] = dict(
                problems=shared,
                jnp=_summary_at(at, opt[shared], its_cmp),
                median_cost_ratio=_med(mine[both] / theirs[both]),
                # not worse: at most OMPL's cost (+1e-9), or both failed
                jnp_not_worse=int(((mine <= theirs + 1e-9) | ~np.isfinite(theirs)).sum()),
                jnp_solved=int(np.isfinite(mine).sum()),
                ompl_solved=int(np.isfinite(theirs).sum()),
            )
        r["speedup_vs_ompl"] = speedup.get(str(B))
        jnp_res[str(B)] = r
        del res

    bar.set_description("done")
    bar.close()
    goal_B = "64" if "64" in jnp_res else None
    out = dict(
        machine=machine.describe(),
        quick=quick,
        seed=seed,
        settings=dict(
            st,
            batch_sizes=list(st["batch_sizes"]),
            cost_checkpoints=its_cmp,
            map_size=MAP_SIZE,
            min_start_goal_dist=MIN_START_GOAL_DIST,
        ),
        planner_config={k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
        speedup_divisor=div,
        speedup_divisor_note=div_note,
        speedup_vs_ompl=speedup,
        cost_vs_ompl=cost_vs_ompl,
        goal_check=None
        if goal_B is None or goal_B not in speedup
        else dict(
            B=64,
            target_speedup=5.0,
            speedup=speedup[goal_B],
            speedup_met=speedup[goal_B] >= 5.0,
            median_cost_ratio_vs_ompl=cost_vs_ompl[goal_B]["median_cost_ratio"],
            cost_tolerance=COST_TOLERANCE,
            cost_met=cost_vs_ompl[goal_B]["median_cost_ratio"] <= 1.0 + COST_TOLERANCE,
        ),
        jnp=jnp_res,
        ompl=ompl,
        numpy_reference=ref,
        problems=[
            dict(problem=b, map=names[b], start=start[b], goal=goal[b], opt=opt[b])
            for b in range(n_prob)
        ],
        problems_s=problems_s,
        load_avg_at_start=load_at_start,
        maxrss_mb_after_problems=rss_start,
        gpu_note=GPU_NOTE,
        total_wall_s=time.perf_counter() - t_all,
    )
    out = to_json(out)
    (out_dir / "bench.json").write_text(json.dumps(out, indent=1) + "\n")
    (out_dir / "bench.md").write_text(render_markdown(out))
    return out


# ---------------------------------------------------------------------------------------------
# markdown
# ---------------------------------------------------------------------------------------------


def _f(x, fmt="{:.0f}", none="-"):
    if x is None:
        return none
    if isinstance(x, float) and math.isnan(x):
        return none
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return fmt.format(x)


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


def render_markdown(d: dict) -> str:
    m, st, cfg = d["machine"], d["settings"], d["planner_config"]
    its = st["cost_checkpoints"]
    L = [
        "# Planner benchmark: batched jnp RRT* vs OMPL RRTstar vs NumPy RRT*",
        "",
        f"Machine: {m['cpu_model']}, {m['cpu_affinity']} cores available "
        f"({m['cpu_count']} online), {m['platform']}; jax {m['jax_version']} on "
        f"`{m['backend']}` ({m['device_kind']} x {m['device_count']}), ompl "
        f"{m['ompl_version']}; {m['date_utc']}. Load average (1/5/15 min) at start "
        f"{', '.join(f'{x:.2f}' for x in d['load_avg_at_start'])}, at end "
        f"{', '.join(f'{x:.2f}' for x in m['load_avg_1_5_15'])} (other processes share the "
        "cores when these exceed the benchmark's own ~1).",
        "",
        f"Problems: {len(d['problems'])} on {MAP_SIZE} x {MAP_SIZE} maps (round-robin over "
        f"{', '.join(dict.fromkeys(p['map'] for p in d['problems']))}), start and goal at least "
        f"{st['min_start_goal_dist']:.0f} cells apart; exact optima by visibility graph. "
        f"Every peer: RRT*, {cfg['iterations']} iterations, range {cfg['step']}, goal bias "
        f"{cfg['goal_bias']}, goal radius {cfg['goal_radius']}, rewire factor "
        f"{cfg['rewire_factor']}, radius neighbours (jnp: max_nodes {cfg['max_nodes']}, "
        f"k_near {cfg['k_near']}). B = b runs problems 0..b-1 at once.",
        "",
        "## Throughput",
        "",
        "| peer | B | it/s per problem | aggregate it/s | aggregate it/s per core "
        "| speedup vs OMPL | CPU busy (cores) | compile s | median time to 1st solution "
        "| success | median cost / opt | peak RSS MB |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for B, r in d["jnp"].items():
        L.append(
            f"| jnp rrt_star | {B} | {_f(r['it_s_per_problem'])} | {_f(r['it_s_aggregate'])} "
            f"| {_f(r['it_s_aggregate_per_core'])} | {_f(r['speedup_vs_ompl'], '{:.3f}x')} "
            f"| {_f(r['cpu_util'], '{:.2f}')} | {_f(r['compile_s'], '{:.1f}')} "
            f"| {_f(r['time_to_first_s_median'], '{:.4f} s')} | {_f(r['success_rate'], '{:.0%}')} "
            f"| {_f(r['cost_over_opt_median'], '{:.3f}')} | {_f(r['maxrss_mb_after'])} |"
        )
    o = d["ompl"]
    if "it_s" in o:
        L.append(
            f"| OMPL RRTstar (1 thread) | 1 x {len(o['problems'])} | {_f(o['it_s'])} "
            f"| {_f(o['it_s'])} | {_f(o['it_s'])} | 1x | {_f(o['cpu_util'], '{:.2f}')} | - "
            f"| {_f(o['time_to_first_s_median'], '{:.4f} s')} | {_f(o['success_rate'], '{:.0%}')} "
            f"| {_f(o['cost_over_opt_median'], '{:.3f}')} | {_f(o['maxrss_mb_after'])} |"
        )
    n = d["numpy_reference"]
    L.append(
        f"| NumPy RRT* reference | 1 x {len(n['problems'])} | {_f(n['it_s'])} | {_f(n['it_s'])} "
        f"| {_f(n['it_s'])} | - | - | - | {_f(n['time_to_first_s_median'], '{:.4f} s')} "
        f"| {_f(n['success_rate'], '{:.0%}')} | {_f(n['cost_over_opt_median'], '{:.3f}')} "
        f"| {_f(n['maxrss_mb_after'])} |"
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
    if m["backend"] == "cpu" and busy and max(busy) < 1.3 and d["speedup_divisor"] > 1:
        L += [
            "",
            f"XLA:CPU ran the planner on about one core (CPU busy <= {max(busy):.2f}), so "
            f"dividing by {d['speedup_divisor']:g} cores charges it for a core it left idle.",
        ]
    L += [
        "",
        "## Cost at equal iterations",
        "",
        f"Median of cost / exact optimum after the same number of iterations, on the OMPL "
        f"problems ({', '.join(map(str, o.get('problems', [])))}; the jnp rows use those of "
        "them inside the batch) and on the NumPy problems (their own rows). A failure counts as "
        "infinite cost.",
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
    ]
    for B, cv in d["cost_vs_ompl"].items():
        L.append(
            f"- B={B}: median ratio {_f(cv['median_cost_ratio'], '{:.3f}')}, jnp not worse "
            f"on {cv['jnp_not_worse']}/{len(cv['problems'])}, solved jnp "
            f"{cv['jnp_solved']} / OMPL {cv['ompl_solved']}."
        )
    gc = d.get("goal_check")
    L += ["", "## Goal", ""]
    if gc:
        L.append(
            f"Target: at B = 64, aggregate it/s per core >= 5x OMPL's single-thread it/s at equal "
            f"or better cost. Measured: **{gc['speedup']:.3f}x** "
            f"({'met' if gc['speedup_met'] else 'NOT met'}); median cost ratio jnp / OMPL on the "
            f"shared problems {_f(gc['median_cost_ratio_vs_ompl'], '{:.3f}')} "
            f"({'met' if gc['cost_met'] else 'NOT met'}: equal means within "
            f"{gc['cost_tolerance']:.0%})."
        )
    else:
        L.append("Not evaluated in this run (needs B = 64 and OMPL).")
    L += ["", "## Checks", ""]
    for B, r in d["jnp"].items():
        L.append(
            f"- jnp B={B}: invalid paths (exact check) {len(r['invalid_paths'])}, below the exact "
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
    L += [
        "",
        "## On a GPU",
        "",
        d["gpu_note"],
        "",
        f"Total benchmark wall time {d['total_wall_s']:.0f} s.",
        "",
    ]
    return "\n".join(L)
