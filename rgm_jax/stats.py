"""Iterations to a target, right-censored at the budget: per-problem statistics and speedups.

A run that never reaches its target (a first path, a cost within 5 % of the optimum) within
the budget of ``budget`` iterations is *censored* there: all we know is that it needed more.
Each problem's S runs are summarised by their **restricted mean**: the mean of
min(iterations, budget), which is the area under the run's survival curve up to the budget
(the restricted mean survival time). It is defined whatever the number of censored runs, so
every method is compared on every problem, one common set; the price is that it understates a
method that often misses the budget (a censored run counts as reaching it at the budget), so
``success`` at the budget is reported beside every speedup, and a ratio of two heavily
censored restricted means is pulled towards 1, never away from it.

``speedup`` compares a baseline with a new method problem by problem: the ratio of restricted
means, baseline over new (> 1: the new method needs fewer iterations), and over a set of
problems the median of those ratios. Its 95 % interval comes from a two-level bootstrap: maps
are drawn with replacement (problems on one map are not independent), then within every drawn
problem its runs with replacement. Run k of the baseline and of the new method share a seed
(the planner's common random numbers), so one draw of run indices serves both: the pairing is
kept.
"""

from __future__ import annotations

import numpy as np
from flax import struct


@struct.dataclass
class Speedup:
    """A baseline against a new method over a set of problems (``speedup``)."""

    median: float | None  # over problems of the ratio of restricted means; None: no problems
    ci95: tuple  # (low, high), the two-level bootstrap's 2.5 and 97.5 percentiles
    maps: int
    problems: int
    runs: int  # per method
    success_base: float | None  # shares of runs within the budget
    success_new: float | None


def restricted_mean(it_SxB, budget: int) -> np.ndarray:
    """Per problem ``[B]``: the mean over runs of min(iterations, budget) (``inf``, a run that
    never reached the target, counts as the budget)."""
    it = np.asarray(it_SxB, np.float64)
    if it.ndim != 2:
        raise ValueError(f"it_SxB must be [runs, problems], got shape {it.shape}")
    if budget <= 0:
        raise ValueError(f"budget={budget}: must be positive")
    return np.minimum(it, budget).mean(axis=0)


def success(it_SxB, budget: int) -> float:
    """The share of runs that reached the target within the budget."""
    return float(np.mean(np.asarray(it_SxB, np.float64) <= budget))


def ratios(base_SxB, new_SxB, budget: int) -> np.ndarray:
    """Per problem ``[B]``: the baseline's restricted mean over the new method's (> 1: the new
    method needs fewer iterations). Iterations are >= 1 wherever a run reaches its target at
    all; the floor only guards a 0."""
    return restricted_mean(base_SxB, budget) / np.maximum(restricted_mean(new_SxB, budget), 1.0)


def speedup(base_SxB, new_SxB, budget: int, rng: np.random.Generator, *, map_id_B=None,
            n_boot: int = 2000) -> Speedup:
    """Baseline over new, per problem the ratio of restricted means, over problems its median,
    with a 95 % two-level bootstrap interval (maps, then runs within each problem; percentile
    method). ``map_id_B`` names each problem's map (default: every problem its own map).

    Returns the median, its interval, how many maps, problems and runs (per method) it rests
    on, and both methods' success at the budget."""
    a = np.minimum(np.asarray(base_SxB, np.float64), budget)
    b = np.minimum(np.asarray(new_SxB, np.float64), budget)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"base_SxB {a.shape} and new_SxB {b.shape} must be equal [runs, "
                         "problems]")
    S, B = a.shape
    map_id = np.arange(B) if map_id_B is None else np.asarray(map_id_B)
    if map_id.shape != (B,):
        raise ValueError(f"map_id_B must have one entry a problem ({B}), got {map_id.shape}")
    if B == 0:
        return Speedup(median=None, ci95=(None, None), maps=0, problems=0, runs=0,
                       success_base=None, success_new=None)
    out = dict(maps=int(len(np.unique(map_id))), problems=int(B), runs=int(S * B),
               success_base=success(base_SxB, budget), success_new=success(new_SxB, budget))
    _, inv = np.unique(map_id, return_inverse=True)
    members = [np.flatnonzero(inv == m) for m in range(inv.max() + 1)]
    boot = np.empty(n_boot)
    for i in range(n_boot):
        P = np.concatenate([members[m] for m in rng.integers(0, len(members), len(members))])
        k = rng.integers(0, S, (S, len(P)))  # the same run draws for both: pairs kept
        boot[i] = np.median(ratios(np.take_along_axis(a[:, P], k, 0),
                                   np.take_along_axis(b[:, P], k, 0), budget))
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return Speedup(median=float(np.median(ratios(a, b, budget))), ci95=(float(lo), float(hi)),
                   **out)
