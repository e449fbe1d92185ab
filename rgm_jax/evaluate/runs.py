"""Planning runs and their speedups: how many fewer iterations HRRT* needs with a heuristic.

Planning (``planning_runs``): S seeds of each of B problems in one ``plan_batch`` call per
algorithm, with the exact optimum known, so every run reports its first-solution iteration and
the first iteration within 1, 5 and 10 % of the optimum (never reached: ``inf``, which the
statistics treat as censored at the budget, ``stats``). ``speedup`` is the paper's comparison
made a number: per problem, the baseline's restricted mean iterations over the new method's;
over problems, the median of those ratios with a two-level bootstrap interval (maps, then
runs), beside both methods' success at the budget. An *efficient* heuristic (the paper's term,
made concrete) is safe, connected, and its HRRT* restricted mean iterations to within 5 % of
the optimum is below RRT*'s.

Results are the typed containers of ``rgm_jax.evaluate.results`` (``Scores``, ``Runs``,
``SetResult``, ``SetSummary``).
"""

from __future__ import annotations

import functools
import time

import jax
import numpy as np

from rgm_jax import encodings, geometry, timing
from rgm_jax.encodings import layout_hash, model_maps, to_model_res
from rgm_jax.evaluate import stats
from rgm_jax.evaluate.config import EvalConfig, planner_config
from rgm_jax.evaluate.quality import heuristic_metrics, iou, optimal_costs
from rgm_jax.evaluate.results import ProblemSet, Runs, Scores, SetResult, Solved
from rgm_jax.planner import plan_batch
from rgm_jax.planner.rrt import UNKNOWN
from rgm_jax.train import infer
from rgm_jax.train.step import TrainState


def planning_runs(occ_BxHxW, start_Bx2, goal_Bx2, heuristic_BxHxW, opt_B, algorithm: str,
                  cfg: EvalConfig, key: jax.Array) -> Runs:
    """``cfg.seeds`` runs of ``algorithm`` on each of the B problems in one batched call, timed
    with its compilation left out. The keys depend only on ``key``, so two algorithms given
    the same key see the same seeds. With ``cfg.stop_at_target`` a run ends at that target
    (its first-path and target iterations are the full run's, bit for bit); what it did not
    run to see is nan: its final cost, its cost curve past the stop, the tighter targets."""
    B = len(occ_BxHxW)
    keys = jax.random.split(key, (cfg.seeds, B))
    pc = planner_config(algorithm, cfg)
    heur = heuristic_BxHxW if pc.uses_heuristic else None
    r, run_s, _ = timing.timed(plan_batch, occ_BxHxW, start_Bx2, goal_Bx2, heur, keys, pc,
                               opt_cost_B=np.asarray(opt_B, np.float32))
    r = jax.device_get(r)

    def its(it):  # -1: not within the budget (censored: inf); UNKNOWN: not run to see (nan)
        it = np.asarray(it)
        return np.where(it == UNKNOWN, np.nan, np.where(it < 0, np.inf, it.astype(np.float64)))

    done = np.asarray(r.done_iter)
    stopped = done < cfg.iterations
    # A slot takes its next run at the end of a record chunk: the chunk's time is the run's.
    made = -(-done // pc.record_every) * pc.record_every
    return Runs(first_iter=its(r.first_iter), first_cost=np.asarray(r.first_cost),
                final_cost=np.where(stopped, np.nan, np.asarray(r.cost)),
                success=np.asarray(r.success), hit=its(r.hit_iter),
                cost_curve=np.asarray(r.cost_curve),
                iter_s=np.full(B, run_s / max(int(made.sum()), 1)),
                iters_run=done.astype(np.int64), target_ratios=tuple(cfg.target_ratios))


def ompl_runs(occ_BxHxW, start_Bx2, goal_Bx2, opt_B, cfg: EvalConfig, seed: int) -> Runs:
    """OMPL RRTstar (single thread, ``planner.ompl_peer``) with the RRT* settings of
    ``planner_config("rrt_star", cfg)``: ``cfg.seeds`` runs on each of the B problems. Its
    ``hit`` is the first multiple of ``cfg.ompl_record_every`` whose best path is within the
    ratio (OMPL reports its best cost only between solve calls), so it is late by less than
    that."""
    from rgm_jax.planner.ompl_peer import rrt_star_ompl

    pc = planner_config("rrt_star", cfg)
    S, B, R = cfg.seeds, len(occ_BxHxW), len(cfg.target_ratios)
    first, first_cost, final = (np.full((S, B), np.inf) for _ in range(3))
    hit = np.full((S, B, R), np.inf)
    ok = np.zeros((S, B), bool)
    every = cfg.ompl_record_every
    for b in range(B):
        for k in range(S):
            r = rrt_star_ompl(np.asarray(occ_BxHxW[b], bool), start_Bx2[b], goal_Bx2[b],
                              pc.iterations, pc.step, pc.goal_radius, pc.goal_bias,
                              seed * 100_003 + b * 1009 + k, every,
                              rewire_factor=pc.rewire_factor, k_nearest=pc.neighbors == "knn")
            if r["first_iter"] >= 0:
                first[k, b], first_cost[k, b] = r["first_iter"], r["first_cost"]
            final[k, b], ok[k, b] = r["cost"], r["success"]
            for j, ratio in enumerate(cfg.target_ratios):
                at = np.flatnonzero(r["cost_curve"] <= ratio * opt_B[b])
                if len(at):
                    hit[k, b, j] = (at[0] + 1) * every
    return Runs(first_iter=first, first_cost=first_cost, final_cost=final, success=ok, hit=hit,
                iter_s=np.full(B, np.nan), target_ratios=tuple(cfg.target_ratios))


def key_rng(key: jax.Array) -> np.random.Generator:
    """The bootstrap's generator, seeded by a JAX key (the same key, the same draws)."""
    return np.random.default_rng(np.asarray(jax.random.key_data(key)).ravel())


def speedup(base_SxB, new_SxB, key: jax.Array, budget: int, *, map_id_B=None,
            n_boot: int = 2000) -> stats.Speedup:
    """``stats.speedup`` (restricted means, censored at ``budget``; two-level bootstrap over
    maps and runs) with its resampling seeded by a JAX key."""
    return stats.speedup(base_SxB, new_SxB, budget, key_rng(key), map_id_B=map_id_B,
                         n_boot=n_boot)


def map_ids(occ_BxHxW) -> np.ndarray:
    """Per problem ``[B]``: an integer naming its map, equal for problems on the same layout
    (the bootstrap resamples maps, whose problems are not independent)."""
    keys = [layout_hash(o) for o in np.asarray(occ_BxHxW, bool)]
    return np.unique(np.array(keys), return_inverse=True)[1].astype(np.int64)


def gain_ratio(oracle, model) -> float | None:
    """How far the model's median speedup falls short of the oracle's: oracle / model (1: as
    good as the ground truth; the issue's goal is at most 1.5). None where either is missing;
    inf where only the oracle reached its target on enough problems."""
    if oracle is None or model is None:
        return None
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.float64(oracle) / np.float64(model)
    return None if np.isnan(r) else float(r)


def efficient(scores: Scores, rrt: Runs, hrrt: Runs, budget: int) -> np.ndarray:
    """Per problem: safe, connected, and HRRT*'s restricted mean iterations to within 5 % of
    the optimum below RRT*'s."""
    faster = (stats.restricted_mean(hrrt.near_optimal, budget)
              < stats.restricted_mean(rrt.near_optimal, budget))
    return scores.safe & scores.connected & faster


# What runs beside RRT*: name -> (planner algorithm, which heuristic it samples). The
# corridor is computed from the problem on the spot (its time counted, like the model's);
# the oracle is given (the dataset's ground truth: no time counted); ``lattice_path`` runs no
# planner: the lattice search's path is its answer.
METHODS = {
    "rrt_star": ("rrt_star", None),
    "hrrt_star": ("hrrt_star", "model"),
    "hrrt_star_oracle": ("hrrt_star", "oracle"),
    "hrrt_star_corridor": ("hrrt_star", "corridor"),
    "informed_rrt_star": ("informed_rrt_star", None),
    "hrrt_star_informed": ("hrrt_star_informed", "model"),
    "lattice_path": (None, None),
}
# The methods that learn nothing (the learned heuristic must beat all of them to pay) and
# those that sample the model's heuristic.
CLASSICAL = ("rrt_star", "informed_rrt_star", "hrrt_star_corridor", "lattice_path")
LEARNED = ("hrrt_star", "hrrt_star_informed")


def _each_timed(fn, occ, start, goal):
    """``fn(occ[b], start[b], goal[b])`` for every problem, and its wall seconds ``[B]``
    (numpy and scipy on the host: one core)."""
    out, secs = [], np.empty(len(occ))
    for b, (o, a, g) in enumerate(zip(occ, start, goal, strict=True)):
        t0 = time.perf_counter()
        out.append(fn(o, a, g))
        secs[b] = time.perf_counter() - t0
    return out, secs


def model_heuristic(state, occ, start, goal, key, disk_radius: float):
    """The model's T heuristics for problems at the planning resolution: the maps resampled
    to its input, start and goal scaled with them, the generator's passes. All of it is what
    a user pays for a heuristic, so all of it is timed."""
    s = state.config.size
    st, gl = (encodings.model_points(p, occ.shape[1:], s) for p in (start, goal))
    return infer.predict(state, model_maps(occ, s), st, gl, key, disk_radius=disk_radius)


def _predict_timed(state, occ, start, goal, key, disk_radius: float, repeats: int = 3):
    """The model's outputs for the whole set, and its seconds per problem batched (the set's
    time over B) and one problem at a time (median of ``repeats`` calls on the first)."""
    h, run_s, _ = timing.timed(model_heuristic, state, occ, start, goal, key, disk_radius)
    one = [timing.timed(model_heuristic, state, occ[:1], start[:1], goal[:1], key,
                        disk_radius)[1] for _ in range(repeats)]
    return h, run_s / len(occ), float(np.median(one))


def evaluate_problems(state: TrainState, problems: ProblemSet, key, *,
                      disk_radius: float = 2.0, cfg: EvalConfig = EvalConfig(),
                      methods=tuple(METHODS)) -> SetResult:
    """Heuristic quality, model time and planning runs for a set of problems at the planning
    resolution. The model sees the maps at its input size (``encodings.model_maps``). The
    oracle (the ground truth at the model's resolution, or anything else given) is scored and
    planned with like the model's heuristic; ``methods`` that need an oracle are skipped
    without one."""
    occ = np.asarray(problems.occ, bool)
    start, goal = np.asarray(problems.start), np.asarray(problems.goal)
    oracle = problems.oracle
    s = state.config.size
    occ_m = model_maps(occ, s)
    st, gl = (encodings.model_points(p, occ.shape[1:], s) for p in (start, goal))
    k_pred, k_plan = jax.random.split(key)
    h_T, infer_s, infer1_s = _predict_timed(state, occ, start, goal, k_pred, disk_radius)
    h = h_T[-1]
    scores = heuristic_metrics(h, occ_m, st, gl, oracle, cfg.threshold)
    corr, corr_s = corridors(occ, start, goal, cfg.corridor_eps)
    scores = scores.replace(iou_corridor=iou(h > cfg.threshold,
                                             to_model_res(corr, s) > 0.5))
    oracle_scores = None if oracle is None else heuristic_metrics(oracle, occ_m, st, gl, oracle,
                                                                  cfg.threshold)
    # the exact optimum, unless the caller knows it
    opt = (optimal_costs(occ, start, goal) if problems.opt_cost is None
           else np.asarray(problems.opt_cost, np.float64))
    heur = {"model": h, "oracle": oracle, "corridor": corr}
    runs = {}
    for name in methods:
        alg, which = METHODS[name]
        if alg is None or (which == "oracle" and oracle is None):
            continue
        runs[name] = planning_runs(occ, start, goal, heur.get(which), opt, alg, cfg, k_plan)
    lattice = None
    if "lattice_path" in methods:
        paths, lat_s = _each_timed(geometry.lattice_path, occ, start, goal)
        lattice = Solved(cost=np.array([c for c, _ in paths]), seconds=lat_s)
    B = len(occ)
    res = SetResult(scores=scores, oracle_scores=oracle_scores, opt_cost=opt,
                    map_id=map_ids(occ), runs=runs, heuristic=h,
                    infer_s=np.full(B, infer_s), infer1_s=np.full(B, infer1_s),
                    corridor_s=corr_s, lattice=lattice)
    n = min(cfg.ompl_problems, B)
    if n and "rrt_star" in runs and not _has_ompl():
        import warnings

        warnings.warn("OMPL is not installed (pip install ompl): no OMPL check in this "
                      "evaluation", stacklevel=2)
    elif n and "rrt_star" in runs:
        seed = int(jax.random.randint(k_plan, (), 0, 2**30))
        res = res.replace(ompl=ompl_runs(occ[:n], start[:n], goal[:n], opt[:n], cfg, seed),
                          ompl_problems=np.arange(n))
    return res


def _corridor(occ_HxW, start_2, goal_2, eps: float) -> np.ndarray:
    return geometry.corridor(occ_HxW, start_2, goal_2, eps).astype(np.float32)


def corridors(occ_BxHxW, start_Bx2, goal_Bx2, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """The near-optimal corridor of every problem as a heuristic (1 on its cells, 0 elsewhere,
    float32 ``[B, H, W]`` at the maps' shape) and the seconds each took ``[B]`` (one core)."""
    out, secs = _each_timed(functools.partial(_corridor, eps=eps), occ_BxHxW, start_Bx2,
                            goal_Bx2)
    return np.stack(out), secs


def _has_ompl() -> bool:
    import importlib.util

    return importlib.util.find_spec("ompl") is not None


# Problems by how hard they are for RRT*: its restricted mean iterations to a first path.
