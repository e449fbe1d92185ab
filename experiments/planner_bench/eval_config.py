"""The benchmark at the evaluation's own configuration: what ``rgm-jax eval`` pays an iteration.

Test problems of the ``small`` dataset at 64 x 64 (round robin over its five families), the
evaluation's budget and buffers (``evaluate.planner_config``: 6000 iterations, 6001 slots,
heuristic_prob 0.45), every planner method of ``evaluate.METHODS`` (the model's heuristics from
the shipped checkpoint, the oracle the dataset's ground truth, the corridor computed), one call
of ``problems x seeds`` runs as the evaluation makes it, with runs stopping at 5 % (the
evaluation's default) and running their whole budget. Beside each rate: the counters that
explain it (fallback scans per iteration, truncated near sets). OMPL's RRTstar on a few of the
same problems with the evaluation's RRT* settings, twice: with the project's Python validity
checker, and with OMPL's C++ ``AllValidStateValidityChecker``, which checks nothing. OMPL has
no C++ grid checker in its Python bindings, so the second is an upper bound on what a C++
checker would give (a real one costs a little per motion, and finds collisions, so its trees
are not the open-map trees this one grows); both carry the Python termination callback.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def planners() -> dict:
    """The methods of ``evaluate.METHODS`` that run the planner (``lattice_path`` runs none).
    Imported when called: JAX must load after the caller splits the CPU into devices."""
    from rgm_jax import evaluate

    return {m: v for m, v in evaluate.METHODS.items() if v[0] is not None}


def steps(quick: bool) -> int:
    """Progress-bar steps of both rows: 2 stop modes x the planner methods, 2 OMPL checkers,
    and the buffer row's rounds x 3 sizes."""
    return 2 * len(planners()) + 2 + (1 if quick else 3) * 3


def _problems(data_dir: str, n: int):
    from rgm_jax.evaluate import suite as eval_suite

    sets = eval_suite.dataset_sets(data_dir, n, "test")
    fams = sorted(sets)
    order = [(f, i) for i in range(n) for f in fams][:n]  # round robin over the families
    take = lambda k: np.stack([getattr(sets[f], k)[i] for f, i in order])  # noqa: E731
    return take("occ"), take("start"), take("goal"), take("oracle"), [f for f, _ in order]


def eval_config_row(data_dir: str, *, problems: int = 32, seeds: int = 2, n_ompl: int = 4,
                    quick: bool = False, bar=None, cores: int = 1,
                    checkpoint: str | None = None) -> dict:
    """The evaluation-configuration row: per method and stop mode, problem-iterations per
    second (aggregate and per core), microseconds per problem-iteration, iterations made and
    the fallback counters; OMPL with both checkers. ``quick``: 600 iterations, 4 problems."""
    import jax

    from rgm_jax import encodings, evaluate, timing
    from rgm_jax.planner import plan_batch
    from rgm_jax.planner.ompl_peer import rrt_star_ompl
    from rgm_jax.train import checkpoint as ckpt
    from rgm_jax.train import infer

    if quick:
        problems, seeds, n_ompl = 4, 2, 1
    ecfg = evaluate.EvalConfig(seeds=seeds, iterations=600 if quick else 6000)
    occ, start, goal, oracle, fams = _problems(data_dir, problems)
    opt = evaluate.optimal_costs(occ, start, goal)
    state, meta = ckpt.load(checkpoint or ROOT / "checkpoints" / "small")
    s = state.config.size
    sc = s / occ.shape[-1]
    model = infer.predict(state, encodings.model_maps(occ, s), start * sc, goal * sc,
                          jax.random.key(0), disk_radius=ckpt.disk_radius(meta))[-1]
    heur = {"model": model, "oracle": oracle,
            "corridor": evaluate.corridors(occ, start, goal, ecfg.corridor_eps)[0]}
    keys = jax.random.split(jax.random.key(0), (seeds, problems))
    rows = {}
    for stop in (1.05, None):
        cfg = dataclasses.replace(ecfg, stop_at_target=stop)
        mode = "stop_at_5pct" if stop else "full_runs"
        rows[mode] = {}
        for name, (alg, which) in planners().items():
            if bar is not None:
                bar.set_description(f"eval config: {name}, {mode}")
            pc = evaluate.planner_config(alg, cfg)
            h = None if which is None else heur[which].astype(np.float32)
            r, run_s, comp_s = timing.timed(plan_batch, occ, start, goal, h, keys, pc,
                                            opt_cost_B=opt.astype(np.float32))
            r = jax.device_get(r)
            made = -(-np.asarray(r.done_iter) // pc.record_every) * pc.record_every
            its = int(made.sum())
            scans = np.asarray(r.n_scans).reshape(-1, 3).sum(0)
            rows[mode][name] = dict(
                runs=int(made.size), iterations_made=its,
                iterations_made_per_run=its / made.size, seconds=run_s, compile_s=comp_s,
                it_per_s=its / run_s, it_per_s_per_core=its / run_s / cores,
                us_per_it=run_s / its * 1e6,
                fallback_scans_per_it=dict(zip(("nearest", "near_set", "goal"),
                                               (scans / its).tolist(), strict=True)),
                truncated_per_it=float(np.sum(r.n_truncated) / its),
                nodes_mean=float(np.mean(r.nodes)),
                within_5pct=float(np.mean(np.asarray(r.hit_iter)[..., 1] > 0)))
            if bar is not None:
                bar.update(1)
    pc = evaluate.planner_config("rrt_star", ecfg)
    ompl = {}
    for mode, all_valid in (("python_checker", False), ("cpp_all_valid", True)):
        if bar is not None:
            bar.set_description(f"eval config: OMPL, {mode}")
        its = wall = 0.0
        nodes = []
        for b in range(min(n_ompl, problems)):
            o = rrt_star_ompl(occ[b], start[b], goal[b], pc.iterations, pc.step, pc.goal_radius,
                              pc.goal_bias, b, pc.iterations, rewire_factor=pc.rewire_factor,
                              all_valid=all_valid)
            its += o["iterations"]
            wall += o["wall_s"]
            nodes.append(o["nodes"])
        ompl[mode] = dict(problems=min(n_ompl, problems), iterations=int(its), wall_s=wall,
                          it_per_s=its / wall, nodes_mean=float(np.mean(nodes)))
        if bar is not None:
            bar.update(1)
    vs = {}
    for mode, by in rows.items():
        jn = by["rrt_star"]["it_per_s_per_core"]
        vs[mode] = {k: jn / o["it_per_s"] for k, o in ompl.items()}
    return dict(
        data=os.path.relpath(data_dir, ROOT), split="test", problems=problems, seeds=seeds,
        families=sorted(set(fams)), iterations=ecfg.iterations,
        max_nodes=evaluate.planner_config("rrt_star", ecfg).max_nodes,
        heuristic_prob=ecfg.heuristic_prob, cores=cores, jnp=rows, ompl=ompl,
        rrt_star_per_core_vs_ompl=vs)


def buffer_row(*, quick: bool = False, bar=None, cores: int = 1) -> dict:
    """The same 1000 RRT* iterations (16 problems on the fixed wall map, 64 x 64) with 2048,
    6001 and 8192 slots: the used-prefix work should make the buffer's size matter little while
    the tree fits. Three alternating rounds, medians."""
    import jax

    from rgm_jax import geometry, timing
    from rgm_jax.data import maps
    from rgm_jax.planner import PlannerConfig, plan_batch

    its = 300 if quick else 1000
    fixed = dict(maps.fixed_maps(64))
    name = "wall_gap"
    occ1 = np.asarray(fixed[name], bool)
    free = np.argwhere(~occ1)
    rng = np.random.default_rng(0)
    B = 16
    pick = free[rng.choice(len(free), 2 * B, replace=False)][:, ::-1] + 0.5
    start, goal = pick[:B], pick[B:]
    occ = np.broadcast_to(occ1, (B,) + occ1.shape)
    opt = np.array([geometry.optimal_cost(occ1, a, b)[0] for a, b in zip(start, goal,
                                                                          strict=True)])
    keys = jax.random.split(jax.random.key(1), B)
    sizes = (2048, 6001, 8192)
    times = {N: [] for N in sizes}
    res = {}
    for _ in range(1 if quick else 3):
        for N in sizes:
            cfg = PlannerConfig(algorithm="rrt_star", iterations=its, max_nodes=N,
                                keep_tree=False, max_path=2)
            r, run_s, _ = timing.timed(plan_batch, occ, start, goal, None, keys, cfg,
                                       opt_cost_B=opt.astype(np.float32))
            times[N].append(run_s)
            res[N] = jax.device_get(r.first_iter)
            if bar is not None:
                bar.update(1)
    med = {N: float(np.median(t)) for N, t in times.items()}
    return dict(map=name, problems=B, iterations=its, seconds=times, median_s=med,
                ratio_6001_vs_2048=med[6001] / med[2048], target_ratio=1.3,
                met=med[6001] / med[2048] <= 1.3,
                same_first_iter=bool(all(np.array_equal(res[N], res[2048]) for N in sizes)))
