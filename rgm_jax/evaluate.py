"""Evaluation: how good is a heuristic, and how many fewer iterations HRRT* needs with it.

Heuristic quality (``heuristic_metrics``), per problem, with H = {cells with h > threshold}:

- ``mass_on_obstacles``: the share of the heuristic's mass (sum of h) on obstacle cells;
  ``safe``: no cell of H is an obstacle;
- ``connected``: H's free cells plus the start and goal cells hold a 4-connected chain from
  the start cell to the goal cell (``ground_truth.connects``), as the problems and the planner's
  grid are 4-connected; ``connected_8`` allows corner steps (what earlier tables reported);
- ``iou``, ``dice``: H against the ground truth's cells > 0.5 (whichever the dataset holds);
  ``iou_corridor``: H against the near-optimal corridor (cells on a path within
  ``EvalConfig.corridor_eps`` of the optimum, ``geometry.corridor``), so that IoU is known
  against both ground truths;
  ``area_ratio``: |H| / free cells.

Planning (``planning_runs``): S seeds of each of B problems in one ``plan_batch`` call per
algorithm, with the exact optimum known, so every run reports its first-solution iteration and
the first iteration within 1, 5 and 10 % of the optimum (never reached: ``inf``, which the
statistics treat as censored at the budget, ``stats``). ``speedup`` is the paper's comparison
made a number: per problem, the baseline's restricted mean iterations over the new method's;
over problems, the median of those ratios with a two-level bootstrap interval (maps, then
runs), beside both methods' success at the budget. An *efficient* heuristic (the paper's term,
made concrete) is safe, connected, and its HRRT* restricted mean iterations to within 5 % of
the optimum is below RRT*'s.

Time (``timing_summary``): the model's seconds per problem (batched and at batch 1) and each
method's seconds per iteration (its batched call, compilation left out), so that the planner
time HRRT* saves and the net of it after the model's time are known per problem. Wall time
(``wall_time``): every method's milliseconds per problem to a first path and to within 5 %,
the heuristic's time included, which is the comparison a user choosing a method needs; beside
the learned heuristic it holds two methods that learn nothing and know the map: HRRT* on the
near-optimal corridor computed on the spot (``hrrt_star_corridor``, the model's training
label) and the lattice search's path itself (``lattice_path``, no sampling at all).

Results are the typed containers of ``rgm_jax.results`` (``Scores``, ``Runs``, ``SetResult``,
``SetSummary``).
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import numpy as np

from rgm_jax import data, geometry, ground_truth, infer, stats, timing, train
from rgm_jax.planner import PlannerConfig, plan_batch
from rgm_jax.planner.rrt import UNKNOWN
from rgm_jax.results import (
    ByDifficulty,
    GainRatio,
    MethodSummary,
    MethodTime,
    OmplCheck,
    ProblemSet,
    Runs,
    Scores,
    SetResult,
    SetSummary,
    Solved,
    Success,
    Timing,
)


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    threshold: float = 0.5  # h > threshold is "in the heuristic"
    seeds: int = 16  # runs per problem and algorithm (the paper's four-map figure: 120)
    iterations: int = 6000  # chosen on validation: experiments/budget.py, docs/config.md
    step: float = 3.0
    goal_radius: float = PlannerConfig.goal_radius  # nodes this close try to join the goal
    # HRRT* samples the heuristic with this probability: chosen on validation for the shipped
    # model (docs/evaluation.md); the planner's own default is the paper's P_h = 0.4.
    heuristic_prob: float = 0.45
    heuristic_mode: str = "proportional"  # how (PlannerConfig.heuristic_mode)
    # HRRT* stops sampling a heuristic that has not led to a path by this iteration
    # (PlannerConfig.fallback_after); None: it samples it for the whole budget.
    fallback_after: int | None = None
    target_ratios: tuple[float, ...] = (1.01, 1.05, 1.10)
    n_boot: int = 2000
    seed: int = 0
    # OMPL's RRTstar on the first ``ompl_problems`` problems of each set (0: none), an outside
    # check on the RRT* baseline; its hit iterations are known to ``ompl_record_every``.
    ompl_problems: int = 4
    ompl_record_every: int = 20
    # A run stops once within this ratio of its optimum, the last target the summaries
    # report, and hands its slot to the next run (PlannerConfig.stop_at_target): the
    # iterations past it change nothing reported but the final cost, the cost curve and the
    # tighter targets, which come back nan. None: every run makes the whole budget (the
    # convergence plots, the final costs).
    stop_at_target: float | None = 1.05
    # The near-optimal corridor that ``hrrt_star_corridor`` samples and ``iou_corridor``
    # scores against: cells on a path within (1 + corridor_eps) of the best (the datasets'
    # ground-truth default, so on them it is the oracle computed on the spot).
    corridor_eps: float = 0.1

    def __post_init__(self):
        if not (isinstance(self.iterations, int) and self.iterations > 0
                and self.iterations % 100 == 0):
            raise ValueError(f"EvalConfig.iterations={self.iterations!r}: a positive multiple "
                             "of 100 (the planner records its best cost every 100)")
        if 1.05 not in self.target_ratios:
            raise ValueError(f"EvalConfig.target_ratios={self.target_ratios}: must hold 1.05 "
                             "(the near-optimal speedup is to within 5 %)")
        if self.stop_at_target is not None and self.stop_at_target not in self.target_ratios:
            raise ValueError(f"EvalConfig.stop_at_target={self.stop_at_target}: None or one of "
                             f"target_ratios {self.target_ratios} (a run stops at a target "
                             "it reports)")
        if self.seeds < 1 or self.ompl_problems < 0 or self.iterations % self.ompl_record_every:
            raise ValueError("EvalConfig: seeds >= 1, ompl_problems >= 0, and iterations a "
                             "multiple of ompl_record_every")
        if self.fallback_after is not None and (not isinstance(self.fallback_after, int)
                                                or isinstance(self.fallback_after, bool)
                                                or self.fallback_after < 0):
            raise ValueError(f"EvalConfig.fallback_after={self.fallback_after!r}: must be None "
                             "or an int >= 0")
        if not self.corridor_eps >= 0:
            raise ValueError(f"EvalConfig.corridor_eps={self.corridor_eps!r}: must be >= 0")


def heuristic_metrics(h_BxSxS, occ_BxSxS, start_Bx2, goal_Bx2, gt_BxSxS=None,
                      threshold: float = 0.5) -> Scores:
    """Per-problem scores ``[B]`` of heuristics ``h`` in [0, 1] on maps ``occ`` (True =
    obstacle), start and goal in the same cells; IoU and Dice only with a ground truth."""
    h = np.asarray(h_BxSxS, np.float32)
    occ = np.asarray(occ_BxSxS, bool)
    if h.shape != occ.shape or h.ndim != 3:
        raise ValueError(f"h_BxSxS {h.shape} and occ_BxSxS {occ.shape} must be equal [B, s, s]")
    H = h > threshold
    ax = (1, 2)
    safe = ~(H & occ).any(ax)
    conn = np.array([ground_truth.connects(H[b] & ~occ[b], start_Bx2[b], goal_Bx2[b], 4)
                     for b in range(len(h))])
    out = dict(
        mass_on_obstacles=(h * occ).sum(ax) / np.maximum(h.sum(ax), 1e-12),
        safe=safe, connected=conn, safe_and_connected=safe & conn,
        connected_8=np.array([ground_truth.connects(H[b] & ~occ[b], start_Bx2[b], goal_Bx2[b])
                              for b in range(len(h))]),
        area_ratio=H.sum(ax) / np.maximum((~occ).sum(ax), 1),
    )
    if gt_BxSxS is not None:
        G = np.asarray(gt_BxSxS) > 0.5
        out["iou"] = iou(H, G)
        out["dice"] = 2 * (H & G).sum(ax) / np.maximum(H.sum(ax) + G.sum(ax), 1)
    return Scores(**out)


def iou(A_BxSxS, B_BxSxS) -> np.ndarray:
    """Per problem ``[B]``: |A & B| / |A | B| of two cell sets (0 where both are empty)."""
    ax = (1, 2)
    return (A_BxSxS & B_BxSxS).sum(ax) / np.maximum((A_BxSxS | B_BxSxS).sum(ax), 1)


def optimal_costs(occ_BxHxW, start_Bx2, goal_Bx2) -> np.ndarray:
    """Exact optimal path lengths ``[B]`` (visibility graph; inf if unreachable)."""
    return np.array([geometry.optimal_cost(o, s, g)[0]
                     for o, s, g in zip(occ_BxHxW, start_Bx2, goal_Bx2, strict=True)])


def planner_config(algorithm: str, cfg: EvalConfig) -> PlannerConfig:
    return PlannerConfig(algorithm=algorithm, iterations=cfg.iterations,
                         max_nodes=cfg.iterations + 1, step=cfg.step,
                         goal_radius=cfg.goal_radius,
                         heuristic_prob=cfg.heuristic_prob, heuristic_mode=cfg.heuristic_mode,
                         heuristic_threshold=cfg.threshold, fallback_after=cfg.fallback_after,
                         target_ratios=cfg.target_ratios, stop_at_target=cfg.stop_at_target,
                         keep_tree=False, max_path=2)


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


def _rng(key: jax.Array) -> np.random.Generator:
    """The bootstrap's generator, seeded by a JAX key (the same key, the same draws)."""
    return np.random.default_rng(np.asarray(jax.random.key_data(key)).ravel())


def speedup(base_SxB, new_SxB, key: jax.Array, budget: int, *, map_id_B=None,
            n_boot: int = 2000) -> stats.Speedup:
    """``stats.speedup`` (restricted means, censored at ``budget``; two-level bootstrap over
    maps and runs) with its resampling seeded by a JAX key."""
    return stats.speedup(base_SxB, new_SxB, budget, _rng(key), map_id_B=map_id_B,
                         n_boot=n_boot)


def map_ids(occ_BxHxW) -> np.ndarray:
    """Per problem ``[B]``: an integer naming its map, equal for problems on the same layout
    (the bootstrap resamples maps, whose problems are not independent)."""
    keys = [data.layout_hash(o) for o in np.asarray(occ_BxHxW, bool)]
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


def _model_heuristic(state, occ, start, goal, key, disk_radius: float):
    """The model's T heuristics for problems at the planning resolution: the maps resampled
    to its input, start and goal scaled with them, the generator's passes. All of it is what
    a user pays for a heuristic, so all of it is timed."""
    s = state.config.size
    st, gl = (infer.model_points(p, occ.shape[1:], s) for p in (start, goal))
    return infer.predict(state, infer.model_maps(occ, s), st, gl, key, disk_radius=disk_radius)


def _predict_timed(state, occ, start, goal, key, disk_radius: float, repeats: int = 3):
    """The model's outputs for the whole set, and its seconds per problem batched (the set's
    time over B) and one problem at a time (median of ``repeats`` calls on the first)."""
    h, run_s, _ = timing.timed(_model_heuristic, state, occ, start, goal, key, disk_radius)
    one = [timing.timed(_model_heuristic, state, occ[:1], start[:1], goal[:1], key,
                        disk_radius)[1] for _ in range(repeats)]
    return h, run_s / len(occ), float(np.median(one))


def evaluate_problems(state: train.TrainState, problems: ProblemSet, key, *,
                      disk_radius: float = 2.0, cfg: EvalConfig = EvalConfig(),
                      methods=tuple(METHODS)) -> SetResult:
    """Heuristic quality, model time and planning runs for a set of problems at the planning
    resolution. The model sees the maps at its input size (``infer.model_maps``). The oracle (the
    ground truth at the model's resolution, or anything else given) is scored and planned with
    like the model's heuristic; ``methods`` that need an oracle are skipped without one."""
    occ = np.asarray(problems.occ, bool)
    start, goal = np.asarray(problems.start), np.asarray(problems.goal)
    oracle = problems.oracle
    s = state.config.size
    occ_m = infer.model_maps(occ, s)
    st, gl = (infer.model_points(p, occ.shape[1:], s) for p in (start, goal))
    k_pred, k_plan = jax.random.split(key)
    h_T, infer_s, infer1_s = _predict_timed(state, occ, start, goal, k_pred, disk_radius)
    h = h_T[-1]
    scores = heuristic_metrics(h, occ_m, st, gl, oracle, cfg.threshold)
    corr, corr_s = corridors(occ, start, goal, cfg.corridor_eps)
    scores = scores.replace(iou_corridor=iou(h > cfg.threshold,
                                             ground_truth.to_model_res(corr, s) > 0.5))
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
    rng = lambda: _rng(key)  # noqa: E731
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
            _rng(key), map_id_B=map_id, n_boot=cfg.n_boot)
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
