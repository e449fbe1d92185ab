"""Evaluation: how good is a heuristic, and how many fewer iterations HRRT* needs with it.

Heuristic quality (``heuristic_metrics``), per problem, with H = {cells with h > threshold}:

- ``mass_on_obstacles``: the share of the heuristic's mass (sum of h) on obstacle cells;
  ``safe``: no cell of H is an obstacle;
- ``connected``: H's free cells plus the start and goal cells hold a 4-connected chain from
  the start cell to the goal cell (``ground_truth.connects``), as the problems and the planner's
  grid are 4-connected; ``connected_8`` allows corner steps (what earlier tables reported);
- ``iou``, ``dice``: H against the ground truth's cells > 0.5 (whichever the dataset holds);
  ``iou_corridor``: H against the near-optimal corridor (cells on a path within 10 % of the
  optimum, ``geometry.corridor``), so that IoU is known against both ground truths;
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
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from rgm_jax import data, geometry, ground_truth, stats, train
from rgm_jax.planner import PlannerConfig, plan_batch


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    threshold: float = 0.5  # h > threshold is "in the heuristic"
    seeds: int = 16  # runs per problem and algorithm (the paper's four-map figure: 120)
    iterations: int = 6000  # chosen on validation: experiments/budget.py, docs/config.md
    step: float = 3.0
    heuristic_prob: float = 0.6  # HRRT* samples the heuristic with this probability
    target_ratios: tuple[float, ...] = (1.01, 1.05, 1.10)
    n_boot: int = 2000
    seed: int = 0
    # OMPL's RRTstar on the first ``ompl_problems`` problems of each set (0: none), an outside
    # check on the RRT* baseline; its hit iterations are known to ``ompl_record_every``.
    ompl_problems: int = 4
    ompl_record_every: int = 20

    def __post_init__(self):
        if not (isinstance(self.iterations, int) and self.iterations > 0
                and self.iterations % 100 == 0):
            raise ValueError(f"EvalConfig.iterations={self.iterations!r}: a positive multiple "
                             "of 100 (the planner records its best cost every 100)")
        if 1.05 not in self.target_ratios:
            raise ValueError(f"EvalConfig.target_ratios={self.target_ratios}: must hold 1.05 "
                             "(the near-optimal speedup is to within 5 %)")
        if self.seeds < 1 or self.ompl_problems < 0 or self.iterations % self.ompl_record_every:
            raise ValueError("EvalConfig: seeds >= 1, ompl_problems >= 0, and iterations a "
                             "multiple of ompl_record_every")


def predict(state: train.TrainState, maps_BxSxS, start_Bx2, goal_Bx2, key, *,
            disk_radius: float = 2.0, batch: int = 64) -> np.ndarray:
    """The generator's T outputs ``[T, B, s, s]`` (eval-mode BatchNorm) for maps at the model's
    resolution, start and goal in model cells."""
    s = state.config.size
    occ = np.asarray(maps_BxSxS)
    if occ.shape[1:] != (s, s):
        raise ValueError(f"maps_BxSxS must be [B, {s}, {s}] for this model, got {occ.shape}")
    out = []
    for i in range(0, len(occ), batch):
        sl = slice(i, i + batch)
        q = data.state_images(np.asarray(start_Bx2)[sl], np.asarray(goal_Bx2)[sl], s,
                              disk_radius)
        m = occ[sl, ..., None].astype(np.float32)
        out.append(np.asarray(train.generate(state, m, q, jax.random.fold_in(key, i)))[..., 0])
    return np.concatenate(out, axis=1)



def heuristic_metrics(h_BxSxS, occ_BxSxS, start_Bx2, goal_Bx2, gt_BxSxS=None,
                      threshold: float = 0.5) -> dict[str, np.ndarray]:
    """Per-problem scores ``[B]`` of heuristics ``h`` in [0, 1] on maps ``occ`` (True =
    obstacle), start and goal in the same cells; IoU and Dice only with a ground truth."""
    h = np.asarray(h_BxSxS, np.float32)
    occ = np.asarray(occ_BxSxS, bool)
    if h.shape != occ.shape or h.ndim != 3:
        raise ValueError(f"h_BxSxS {h.shape} and occ_BxSxS {occ.shape} must be equal [B, s, s]")
    H = h > threshold
    ax = (1, 2)
    out = dict(
        mass_on_obstacles=(h * occ).sum(ax) / np.maximum(h.sum(ax), 1e-12),
        safe=~(H & occ).any(ax),
        connected=np.array([ground_truth.connects(H[b] & ~occ[b], start_Bx2[b], goal_Bx2[b], 4)
                            for b in range(len(h))]),
        connected_8=np.array([ground_truth.connects(H[b] & ~occ[b], start_Bx2[b], goal_Bx2[b])
                              for b in range(len(h))]),
        area_ratio=H.sum(ax) / np.maximum((~occ).sum(ax), 1),
    )
    if gt_BxSxS is not None:
        G = np.asarray(gt_BxSxS) > 0.5
        inter = (H & G).sum(ax)
        out["iou"] = inter / np.maximum((H | G).sum(ax), 1)
        out["dice"] = 2 * inter / np.maximum(H.sum(ax) + G.sum(ax), 1)
    return out


def optimal_costs(occ_BxHxW, start_Bx2, goal_Bx2) -> np.ndarray:
    """Exact optimal path lengths ``[B]`` (visibility graph; inf if unreachable)."""
    return np.array([geometry.optimal_cost(o, s, g)[0]
                     for o, s, g in zip(occ_BxHxW, start_Bx2, goal_Bx2, strict=True)])


def planner_config(algorithm: str, cfg: EvalConfig) -> PlannerConfig:
    return PlannerConfig(algorithm=algorithm, iterations=cfg.iterations,
                         max_nodes=cfg.iterations + 1, step=cfg.step,
                         heuristic_prob=cfg.heuristic_prob, target_ratios=cfg.target_ratios,
                         keep_tree=False, max_path=2)


def planning_runs(occ_BxHxW, start_Bx2, goal_Bx2, heuristic_BxHxW, opt_B, algorithm: str,
                  cfg: EvalConfig, key: jax.Array) -> dict[str, np.ndarray]:
    """``cfg.seeds`` runs of ``algorithm`` on each problem: ``[S, B]`` arrays ``first_iter``
    (inf: no path), ``first_cost``, ``final_cost``, ``success`` and ``hit_<r>`` (iterations to
    cost <= r x optimum, inf: never) for each target ratio; ``cost_curve`` ``[S, B, R]``, the
    best cost after every ``record_every`` (100) iterations. The keys depend only on ``key``,
    so two algorithms given the same key see the same seeds."""
    B = len(occ_BxHxW)
    keys = jax.random.split(key, (cfg.seeds, B))
    pc = planner_config(algorithm, cfg)
    heur = heuristic_BxHxW if pc.uses_heuristic else None
    r = jax.device_get(plan_batch(occ_BxHxW, start_Bx2, goal_Bx2, heur, keys, pc,
                                  opt_cost_B=np.asarray(opt_B, np.float32)))
    never = lambda it: np.where(np.asarray(it) < 0, np.inf, np.asarray(it, np.float64))  # noqa: E731
    out = dict(first_iter=never(r.first_iter), first_cost=np.asarray(r.first_cost),
               final_cost=np.asarray(r.cost), success=np.asarray(r.success),
               cost_curve=np.asarray(r.cost_curve))
    for j, ratio in enumerate(cfg.target_ratios):
        out[f"hit_{ratio:g}"] = never(r.hit_iter[..., j])
    return out


def ompl_runs(occ_BxHxW, start_Bx2, goal_Bx2, opt_B, cfg: EvalConfig, seed: int
              ) -> dict[str, np.ndarray]:
    """OMPL RRTstar (single thread, ``planner.ompl_peer``) with the RRT* settings of
    ``planner_config("rrt_star", cfg)``: ``cfg.seeds`` runs on each of the B problems, the
    fields of ``planning_runs`` as ``[S, B]`` arrays. ``hit_<r>`` is the first multiple of
    ``cfg.ompl_record_every`` whose best path is within r x optimum (OMPL reports its best
    cost only between solve calls), so it is late by less than that."""
    from rgm_jax.planner.ompl_peer import rrt_star_ompl

    pc = planner_config("rrt_star", cfg)
    S, B = cfg.seeds, len(occ_BxHxW)
    f = {k: np.full((S, B), np.inf) for k in ("first_iter", "first_cost", "final_cost")}
    f |= {f"hit_{r:g}": np.full((S, B), np.inf) for r in cfg.target_ratios}
    f["success"] = np.zeros((S, B), bool)
    every = cfg.ompl_record_every
    for b in range(B):
        for k in range(S):
            r = rrt_star_ompl(np.asarray(occ_BxHxW[b], bool), start_Bx2[b], goal_Bx2[b],
                              pc.iterations, pc.step, pc.goal_radius, pc.goal_bias,
                              seed * 100_003 + b * 1009 + k, every,
                              rewire_factor=pc.rewire_factor, k_nearest=pc.neighbors == "knn")
            if r["first_iter"] >= 0:
                f["first_iter"][k, b], f["first_cost"][k, b] = r["first_iter"], r["first_cost"]
            f["final_cost"][k, b], f["success"][k, b] = r["cost"], r["success"]
            for ratio in cfg.target_ratios:
                hit = np.flatnonzero(r["cost_curve"] <= ratio * opt_B[b])
                if len(hit):
                    f[f"hit_{ratio:g}"][k, b] = (hit[0] + 1) * every
    return f


def speedup(base_SxB, new_SxB, key: jax.Array, budget: int, *, map_id_B=None,
            n_boot: int = 2000) -> dict:
    """``stats.speedup`` (restricted means, censored at ``budget``; two-level bootstrap over
    maps and runs) with its resampling seeded by a JAX key."""
    rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).ravel())
    return stats.speedup(base_SxB, new_SxB, budget, rng, map_id_B=map_id_B, n_boot=n_boot)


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


def efficient(metrics: dict, rrt_runs: dict, h_runs: dict, budget: int, ratio: float = 1.05
              ) -> np.ndarray:
    """Per problem: safe, connected, and HRRT*'s restricted mean iterations to within
    ``ratio`` of the optimum below RRT*'s."""
    k = f"hit_{ratio:g}"
    faster = stats.restricted_mean(h_runs[k], budget) < stats.restricted_mean(rrt_runs[k], budget)
    return metrics["safe"] & metrics["connected"] & faster


# What runs beside RRT*: name -> (planner algorithm, which heuristic it samples).
METHODS = {
    "rrt_star": ("rrt_star", None),
    "hrrt_star": ("hrrt_star", "model"),
    "hrrt_star_oracle": ("hrrt_star", "oracle"),
    "informed_rrt_star": ("informed_rrt_star", None),
    "hrrt_star_informed": ("hrrt_star_informed", "model"),
}


def evaluate_problems(state: train.TrainState, occ_BxHxW, start_Bx2, goal_Bx2, key, *,
                      oracle_BxSxS=None, opt_cost_B=None, disk_radius: float = 2.0,
                      cfg: EvalConfig = EvalConfig(), methods=tuple(METHODS)) -> dict:
    """Heuristic quality and planning runs for B problems on maps at the planning resolution
    (start, goal in its cells). The model sees the maps area-resampled to its input size. The
    oracle (the ground truth at the model's resolution, or anything else given) is scored and
    planned with like the model's heuristic. Returns ``{"metrics": {name: [B]}, "oracle_metrics",
    "opt_cost": [B], "map_id": [B], "runs": {method: {field: [S, B]}}, "heuristic": [B, s,
    s]}``."""
    occ = np.asarray(occ_BxHxW, bool)
    s = state.config.size
    scale = s / occ.shape[-1]
    occ_m = ground_truth.to_model_res(occ, s) > 0.5
    st, gl = np.asarray(start_Bx2) * scale, np.asarray(goal_Bx2) * scale
    k_pred, k_plan = jax.random.split(key)
    h = predict(state, occ_m, st, gl, k_pred, disk_radius=disk_radius)[-1]
    out = dict(heuristic=h, metrics=heuristic_metrics(h, occ_m, st, gl, oracle_BxSxS,
                                                      cfg.threshold))
    corr = ground_truth.to_model_res(np.stack([geometry.corridor(o, a, b, 0.1) for o, a, b in
                                               zip(occ, start_Bx2, goal_Bx2, strict=True)]), s)
    H, C = h > cfg.threshold, corr > 0.5
    out["metrics"]["iou_corridor"] = (H & C).sum((1, 2)) / np.maximum((H | C).sum((1, 2)), 1)
    if oracle_BxSxS is not None:
        out["oracle_metrics"] = heuristic_metrics(oracle_BxSxS, occ_m, st, gl, oracle_BxSxS,
                                                  cfg.threshold)
    opt = optimal_costs(occ, start_Bx2, goal_Bx2) if opt_cost_B is None else np.asarray(
        opt_cost_B, np.float64)  # the exact optimum, unless the caller knows it
    out["opt_cost"] = opt
    out["map_id"] = map_ids(occ)
    heur = {"model": h, "oracle": oracle_BxSxS}
    out["runs"] = {}
    for name in methods:
        alg, which = METHODS[name]
        if which == "oracle" and oracle_BxSxS is None:
            continue
        out["runs"][name] = planning_runs(occ, start_Bx2, goal_Bx2, heur.get(which), opt, alg,
                                          cfg, k_plan)
    n = min(cfg.ompl_problems, len(occ))
    if n and "rrt_star" in out["runs"] and not _has_ompl():
        import warnings

        warnings.warn("OMPL is not installed (pip install ompl): no OMPL check in this "
                      "evaluation", stacklevel=2)
    elif n and "rrt_star" in out["runs"]:
        seed = int(jax.random.randint(k_plan, (), 0, 2**30))
        out["ompl"] = ompl_runs(occ[:n], start_Bx2[:n], goal_Bx2[:n], opt[:n], cfg, seed)
        out["ompl_problems"] = np.arange(n)  # which problems of ``runs`` OMPL ran
    return out


def _has_ompl() -> bool:
    import importlib.util

    return importlib.util.find_spec("ompl") is not None


# Problems by how hard they are for RRT*: its restricted mean iterations to a first path.
DIFFICULTY = (("easy (< 300)", 0, 300), ("medium (300-1000)", 300, 1000),
              ("hard (> 1000)", 1000, np.inf))


def summarise(res: dict, key: jax.Array, cfg: EvalConfig = EvalConfig()) -> dict:
    """The numbers of ``evaluate_problems`` a table shows, every one on the same problems:

    - ``maps``, ``problems``, ``runs`` (per method) behind the table;
    - mean heuristic metrics, and the share of problems safe, connected, safe and connected,
      efficient;
    - per method: success at the budget (a first path; within 5 %), the restricted mean
      iterations to each, and first-path success within 1/8, 1/4, 1/2 and all of the budget;
      beside RRT*, the speedups to the first path and to within 5 % (``stats.speedup``);
    - ``informed_near_optimal_speedup``: HRRT* + informed against Informed RRT* (the learned
      heuristic against the best planner that learns nothing), to within 5 %;
    - ``by_difficulty``: HRRT*'s speedups on the problems whose RRT* restricted mean to a
      first path is under 300 iterations, 300-1000, and over 1000."""
    m = res["metrics"]
    base = res["runs"]["rrt_star"]
    T = cfg.iterations
    B = int(len(res["opt_cost"]))
    map_id = res.get("map_id")
    if map_id is None:
        map_id = np.arange(B)
    sp = lambda b, n, mask=slice(None): speedup(b[:, mask], n[:, mask], key, T,  # noqa: E731
                                                map_id_B=map_id[mask], n_boot=cfg.n_boot)
    summ = dict(problems=B, maps=int(len(np.unique(map_id))), runs=int(base["first_iter"].size),
                budget=T, heuristic={k: float(np.mean(v)) for k, v in m.items()})
    summ["heuristic"]["safe_and_connected"] = float(np.mean(m["safe"] & m["connected"]))
    if "hrrt_star" in res["runs"]:
        summ["heuristic"]["efficient"] = float(np.mean(efficient(m, base, res["runs"][
            "hrrt_star"], T)))
    if "oracle_metrics" in res:
        summ["oracle_heuristic"] = {k: float(np.mean(v)) for k, v in res["oracle_metrics"].items()}
    summ["methods"] = {}
    budgets = [T // 8, T // 4, T // 2, T]
    for name, r in res["runs"].items():
        row = dict(success={str(b): float(np.mean(r["first_iter"] <= b)) for b in budgets})
        row["success_at_budget"] = dict(first=stats.success(r["first_iter"], T),
                                        near_optimal=stats.success(r["hit_1.05"], T))
        row["restricted_mean_first_iter"] = float(np.mean(stats.restricted_mean(
            r["first_iter"], T)))
        row["restricted_mean_near_optimal_iter"] = float(np.mean(stats.restricted_mean(
            r["hit_1.05"], T)))
        if name != "rrt_star":
            row["first_solution_speedup"] = sp(base["first_iter"], r["first_iter"])
            row["near_optimal_speedup"] = sp(base["hit_1.05"], r["hit_1.05"])
        summ["methods"][name] = row
    runs = res["runs"]
    if {"informed_rrt_star", "hrrt_star_informed"} <= set(runs):
        summ["informed_near_optimal_speedup"] = sp(runs["informed_rrt_star"]["hit_1.05"],
                                                   runs["hrrt_star_informed"]["hit_1.05"])
    if "hrrt_star" in runs:
        hard = stats.restricted_mean(base["first_iter"], T)
        summ["by_difficulty"] = {}
        for label, lo, hi in DIFFICULTY:
            mask = np.flatnonzero((hard >= lo) & (hard < hi))
            summ["by_difficulty"][label] = dict(
                problems=int(len(mask)),
                first_solution_speedup=sp(base["first_iter"], runs["hrrt_star"]["first_iter"],
                                          mask),
                near_optimal_speedup=sp(base["hit_1.05"], runs["hrrt_star"]["hit_1.05"], mask))
    if {"hrrt_star", "hrrt_star_oracle"} <= set(summ["methods"]):
        summ["oracle_gain_ratio"] = {
            f: gain_ratio(summ["methods"]["hrrt_star_oracle"][f]["median"],
                          summ["methods"]["hrrt_star"][f]["median"])
            for f in ("first_solution_speedup", "near_optimal_speedup")}
    if "ompl" in res:
        # the same problems (the first n) and budgets: is our RRT* baseline a fair one?
        idx = res["ompl_problems"]
        ours = {k: v[:, idx] for k, v in base.items()}
        om = res["ompl"]
        rm = lambda it: float(np.mean(stats.restricted_mean(it, T)))  # noqa: E731
        summ["ompl_check"] = dict(
            problems=len(idx), runs=int(om["first_iter"].size),
            ompl_restricted_mean_first_iter=rm(om["first_iter"]),
            ours_restricted_mean_first_iter=rm(ours["first_iter"]),
            ompl_restricted_mean_near_optimal_iter=rm(om["hit_1.05"]),
            ours_restricted_mean_near_optimal_iter=rm(ours["hit_1.05"]),
            ompl_success=float(np.mean(om["success"])),
            ours_success=float(np.mean(ours["success"])),
            # OMPL's iterations over ours: > 1 means OMPL needs more, our baseline is not slow
            first_solution_ratio=speedup(om["first_iter"], ours["first_iter"], key, T,
                                         map_id_B=map_id[idx], n_boot=cfg.n_boot),
            near_optimal_ratio=speedup(om["hit_1.05"], ours["hit_1.05"], key, T,
                                       map_id_B=map_id[idx], n_boot=cfg.n_boot))
    return summ
