"""Typed results of an evaluation: what goes in (``ProblemSet``), what comes out per problem
(``Scores``, ``Runs``, ``SetResult``) and what a table shows (``SetSummary``, ``EvalSummary``).

Per-problem results are ``flax.struct`` dataclasses of numpy arrays whose problem axis is the
second of run arrays (``[S, B, ...]``) and the first of per-problem ones (``[B, ...]``);
``take`` and ``concat`` select and join problems along it, so a subset (one family) or a union
(a group) is a ``SetResult`` like any other and is summarised by the same code. Summaries
hold Python numbers and are written to JSON by ``io_utils.to_json`` (the schema of
``eval.json``: ``docs/formats.md``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from flax import struct

from rgm_jax.evaluate.stats import Estimate, Speedup


@struct.dataclass
class ProblemSet:
    """B problems: maps at the planning resolution, start and goal in their cells, and what
    is known of them. ``oracle``: the ground truth at the model's resolution ``[B, s, s]``
    (HRRT* with it is the oracle method); ``opt_cost``: exact optima ``[B]`` (computed when
    None); ``group``: the summary group the set belongs to (seen, unseen, mpd, a folder);
    ``source``: where the problems came from, with the split (tables say it)."""

    occ: np.ndarray  # [B, H, W] bool, True = obstacle
    start: np.ndarray  # [B, 2] (x, y)
    goal: np.ndarray  # [B, 2]
    oracle: np.ndarray | None = None
    opt_cost: np.ndarray | None = None
    group: str = struct.field(pytree_node=False, default="")
    source: str = struct.field(pytree_node=False, default="")

    def __len__(self) -> int:
        return len(self.occ)


def _take(x, idx, axis):
    return None if x is None else np.take(np.asarray(x), idx, axis=axis)


def _cat(xs, axis):
    return None if any(x is None for x in xs) else np.concatenate(xs, axis=axis)


@struct.dataclass
class Scores:
    """Heuristic quality per problem ``[B]`` (``evaluate.heuristic_metrics`` defines each), or
    their means over problems (floats) in a summary. ``iou``/``dice`` need a ground truth,
    ``iou_corridor`` the corridor, ``efficient`` planning runs: None where not known."""

    mass_on_obstacles: Any
    safe: Any
    connected: Any
    connected_8: Any
    safe_and_connected: Any
    area_ratio: Any
    iou: Any = None
    dice: Any = None
    iou_corridor: Any = None
    efficient: Any = None

    def take(self, idx) -> Scores:
        return _map_fields(lambda x: _take(x, idx, 0), self)

    @staticmethod
    def concat(xs: list[Scores]) -> Scores:
        return Scores(**{f: _cat([getattr(x, f) for x in xs], 0) for f in _names(Scores)})

    def mean(self) -> Scores:
        return _map_fields(lambda x: None if x is None else float(np.mean(x)), self)


@struct.dataclass
class Runs:
    """S runs of one method on each of B problems; run k of every method on a problem shares
    its seed (common random numbers). Iterations that never came within the budget are inf."""

    first_iter: np.ndarray  # [S, B] iterations to a first path
    first_cost: np.ndarray  # [S, B]
    final_cost: np.ndarray  # [S, B] cost at the budget (nan: the run stopped at its target)
    success: np.ndarray  # [S, B] bool: a path at the end
    # [S, B, R] iterations to a cost <= target_ratios[r] x the optimum (nan: the run stopped
    # at a looser target first, so whether it would have come this close is not known)
    hit: np.ndarray
    # [B] wall seconds per iteration of one run: the batched call's time (compilation left
    # out) over the iterations its runs made; nan where not timed (OMPL's runs)
    iter_s: np.ndarray
    # [S, B, C] best cost every record_every iterations (nan past a run's stop)
    cost_curve: np.ndarray | None = None
    # [S, B] iterations each run made (the budget, or fewer where it stopped at its target)
    iters_run: np.ndarray | None = None
    target_ratios: tuple[float, ...] = struct.field(pytree_node=False, default=(1.01, 1.05, 1.1))

    def hit_at(self, ratio: float) -> np.ndarray:
        """``[S, B]`` iterations to within ``ratio`` of the optimum."""
        for j, r in enumerate(self.target_ratios):
            if math.isclose(r, ratio):
                return self.hit[..., j]
        raise ValueError(f"ratio={ratio}: these runs record {self.target_ratios}")

    @property
    def near_optimal(self) -> np.ndarray:
        """``[S, B]`` iterations to within 5 % of the optimum."""
        return self.hit_at(1.05)

    def take(self, idx) -> Runs:
        return self.replace(**{f: _take(getattr(self, f), idx, 0 if f == "iter_s" else 1)
                               for f in _ARRAY_FIELDS})

    @staticmethod
    def concat(xs: list[Runs]) -> Runs:
        return xs[0].replace(**{f: _cat([getattr(x, f) for x in xs], 0 if f == "iter_s" else 1)
                                for f in _ARRAY_FIELDS})


_ARRAY_FIELDS = ("first_iter", "first_cost", "final_cost", "success", "hit", "iter_s",
                 "cost_curve", "iters_run")


@struct.dataclass
class Solved:
    """A method that returns one path a problem without sampling (``lattice_path``): the
    path's length ``[B]`` (inf: none) and the wall seconds it took ``[B]``, on one core."""

    cost: np.ndarray
    seconds: np.ndarray

    def take(self, idx) -> Solved:
        return Solved(cost=self.cost[idx], seconds=self.seconds[idx])

    @staticmethod
    def concat(xs: list[Solved]) -> Solved:
        return Solved(cost=np.concatenate([x.cost for x in xs]),
                      seconds=np.concatenate([x.seconds for x in xs]))


@struct.dataclass
class SetResult:
    """Everything ``evaluate.evaluate_problems`` measured on B problems."""

    scores: Scores  # of the model's heuristic
    opt_cost: np.ndarray  # [B] exact optima
    map_id: np.ndarray  # [B] equal for problems on one layout (the bootstrap draws maps)
    runs: dict[str, Runs]  # method -> runs
    heuristic: np.ndarray | None = None  # [B, s, s] the model's final output
    oracle_scores: Scores | None = None
    infer_s: np.ndarray | None = None  # [B] the model's seconds per problem, batched
    infer1_s: np.ndarray | None = None  # [B] ... one problem at a time
    ompl: Runs | None = None  # OMPL's RRTstar on the problems ``ompl_problems`` [n]
    ompl_problems: np.ndarray | None = None
    corridor_s: np.ndarray | None = None  # [B] seconds to compute the corridor, one core
    lattice: Solved | None = None  # the lattice path of every problem

    def __len__(self) -> int:
        return len(self.opt_cost)

    def take(self, idx) -> SetResult:
        idx = np.asarray(idx)
        ompl, op = None, None
        if self.ompl is not None:
            pos = {int(p): i for i, p in enumerate(self.ompl_problems)}
            keep = [(j, pos[int(b)]) for j, b in enumerate(idx) if int(b) in pos]
            if keep:
                op = np.array([j for j, _ in keep])
                ompl = self.ompl.take(np.array([i for _, i in keep]))
        return SetResult(
            scores=self.scores.take(idx), opt_cost=self.opt_cost[idx], map_id=self.map_id[idx],
            runs={m: r.take(idx) for m, r in self.runs.items()},
            heuristic=_take(self.heuristic, idx, 0),
            oracle_scores=None if self.oracle_scores is None else self.oracle_scores.take(idx),
            infer_s=_take(self.infer_s, idx, 0), infer1_s=_take(self.infer1_s, idx, 0),
            ompl=ompl, ompl_problems=op, corridor_s=_take(self.corridor_s, idx, 0),
            lattice=None if self.lattice is None else self.lattice.take(idx))

    @staticmethod
    def concat(xs: list[SetResult]) -> SetResult:
        """Problems of several sets as one; map ids stay distinct between sets."""
        off = np.cumsum([0] + [int(x.map_id.max()) + 1 for x in xs[:-1]])
        pos = np.cumsum([0] + [len(x) for x in xs[:-1]])
        has_ompl = all(x.ompl is not None for x in xs)
        return SetResult(
            scores=Scores.concat([x.scores for x in xs]),
            opt_cost=np.concatenate([x.opt_cost for x in xs]),
            map_id=np.concatenate([x.map_id + o for x, o in zip(xs, off, strict=True)]),
            runs={m: Runs.concat([x.runs[m] for x in xs]) for m in xs[0].runs},
            heuristic=_cat([x.heuristic for x in xs], 0),
            oracle_scores=None if any(x.oracle_scores is None for x in xs) else Scores.concat(
                [x.oracle_scores for x in xs]),
            infer_s=_cat([x.infer_s for x in xs], 0), infer1_s=_cat([x.infer1_s for x in xs], 0),
            ompl=Runs.concat([x.ompl for x in xs]) if has_ompl else None,
            ompl_problems=np.concatenate([x.ompl_problems + p for x, p in zip(
                xs, pos, strict=True)]) if has_ompl else None,
            corridor_s=_cat([x.corridor_s for x in xs], 0),
            lattice=None if any(x.lattice is None for x in xs) else Solved.concat(
                [x.lattice for x in xs]))


@struct.dataclass
class Success:
    """Shares of runs within the budget."""

    first: float  # a first path
    near_optimal: float  # within 5 % of the optimum


@struct.dataclass
class MethodSummary:
    success_at_budget: Success
    success: dict[str, float]  # budget -> share of runs with a first path by then
    restricted_mean_first_iter: float  # mean over problems of the restricted means
    restricted_mean_near_optimal_iter: float
    first_solution_speedup: Speedup | None = None  # against RRT* (None for RRT* itself)
    near_optimal_speedup: Speedup | None = None


@struct.dataclass
class ByDifficulty:
    problems: int
    first_solution_speedup: Speedup
    near_optimal_speedup: Speedup


@struct.dataclass
class GainRatio:
    """The oracle's median speedup over the model's (1: the model does as well as the ground
    truth); None where either is missing."""

    first_solution_speedup: float | None
    near_optimal_speedup: float | None


@struct.dataclass
class OmplCheck:
    """Our RRT* against OMPL's RRTstar on the same problems, settings and budget."""

    problems: int
    runs: int
    ompl_restricted_mean_first_iter: float
    ours_restricted_mean_first_iter: float
    ompl_restricted_mean_near_optimal_iter: float
    ours_restricted_mean_near_optimal_iter: float
    ompl_success: float
    ours_success: float
    # OMPL's iterations over ours: > 1 means OMPL needs more, so our baseline is not a slow one
    first_solution_ratio: Speedup
    near_optimal_ratio: Speedup


@struct.dataclass
class Timing:
    """Seconds per problem, means over the set's problems (``evaluate.timing`` defines them).
    Planner time to a target = a problem's restricted mean iterations x its seconds per
    iteration; saved = RRT*'s minus HRRT*'s; net = saved minus the model's batch-1 time."""

    inference_batch1_s: float
    inference_batched_s: float
    iteration_us: dict[str, float]  # method -> wall microseconds per iteration of one run
    rrt_first_s: float
    hrrt_first_s: float
    rrt_near_optimal_s: float
    hrrt_near_optimal_s: float
    net_saved_first_s: float
    net_saved_near_optimal_s: float
    net_positive_near_optimal: float  # share of problems whose net time saved is > 0
    # method -> iterations a run made, mean over runs (the budget unless runs stopped at
    # their target): what iteration_us divides the planner's time by
    iterations_run: dict[str, float] | None = None


@struct.dataclass
class MethodTime:
    """One method's wall milliseconds per problem, its heuristic's time included
    (``evaluate.wall_time``): per run the time to the target, or the time it spent before
    giving up at the budget (censored), so a problem's mean is what it costs solved or not;
    over problems the mean with its two-level bootstrap interval and the median, beside the
    share of runs that reached the target. Speedups: RRT*'s time over this method's (median
    of ratios and ratio of means)."""

    heuristic_ms: float  # mean over problems of the heuristic's own time (0: none or given)
    first: Estimate  # ms to a first path
    near_optimal: Estimate  # ms to within 5 % of the optimum
    first_speedup: Speedup | None = None
    near_optimal_speedup: Speedup | None = None


@struct.dataclass
class SetSummary:
    """The numbers a table shows for one set of problems, every one on the same problems."""

    problems: int
    maps: int
    runs: int  # per method
    budget: int
    heuristic: Scores  # means over problems (safe, connected, ...: shares)
    methods: dict[str, MethodSummary]
    # HRRT*'s speedups over RRT*, repeated at the top (eval.json's headline fields)
    first_solution_speedup: Speedup | None = None
    near_optimal_speedup: Speedup | None = None
    # HRRT* + informed sampling over Informed RRT*, to within 5 %
    informed_near_optimal_speedup: Speedup | None = None
    oracle_heuristic: Scores | None = None
    oracle_gain_ratio: GainRatio | None = None
    by_difficulty: dict[str, ByDifficulty] | None = None
    ompl_check: OmplCheck | None = None
    timing: Timing | None = None
    # method -> wall time per problem, heuristic included; "<method>/batched": the model's
    # time batched instead of at batch 1
    wall_time: dict[str, MethodTime] | None = None
    # share of problems on which a learned method (HRRT*, HRRT* + informed; the model at
    # batch 1) reaches 5 % sooner in wall time than every method that learns nothing
    learned_wins_near_optimal: float | None = None
    # the method that learns nothing with the smallest mean time to 5 % here, and its time
    # over each learned row's (> 1: the learned method is sooner)
    best_classical: str | None = None
    learned_vs_best_classical: dict[str, Speedup] | None = None
    # every method that learns nothing against each learned row, the same way
    learned_vs_classical: dict[str, dict[str, Speedup]] | None = None
    lattice_cost_ratio: Estimate | None = None  # the lattice path's length / the optimum
    group: str | None = None
    source: str | None = None  # ProblemSet.source, for a family


@struct.dataclass
class EvalSummary:
    """``eval.json``: the configuration, then a summary per group and per family (set)."""

    config: Any  # evaluate.EvalConfig
    groups: dict[str, SetSummary]
    families: dict[str, SetSummary]
    checkpoint: dict | None = None  # path, step, model name
    machine: dict | None = None  # where it ran (machine.describe)
    wall_s: float | None = None  # the whole evaluation, loading included


def _names(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def _map_fields(fn, obj):
    """``obj`` with ``fn`` applied to each of its fields (a shallow map that, unlike
    ``jax.tree.map``, also visits None and Python numbers)."""
    return obj.replace(**{f: fn(getattr(obj, f)) for f in _names(type(obj))})
