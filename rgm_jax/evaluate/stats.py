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

Beside the median of ratios (the typical problem), every speedup carries the **ratio of
means**: the baseline's mean over problems of its restricted means over the new method's,
which is what a user pays on average over many problems (a few hard problems weigh in it as
they do in the bill), with its interval from the same resamples. The same statistics apply to
wall time (``time_speedup``, ``estimate``): per run the seconds it took to reach the target, or
the seconds it spent before it gave up at its budget (a censored run), so the restricted mean
of a time is what a problem costs whether or not it was solved, with success beside it.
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
    # the mean over problems of the baseline's restricted means over the new method's
    ratio_of_means: float | None = None
    ratio_of_means_ci95: tuple = (None, None)


@struct.dataclass
class Estimate:
    """One method's cost over a set of problems (``estimate``): the mean over problems of
    the per-problem restricted means with its two-level bootstrap interval, their median,
    and the share of runs that reached the target."""

    mean: float | None
    ci95: tuple
    median: float | None
    success: float | None
    problems: int


def restricted_mean(it_SxB, budget: float) -> np.ndarray:
    """Per problem ``[B]``: the mean over runs of min(iterations, budget) (``inf``, a run that
    never reached the target, counts as the budget)."""
    it = np.asarray(it_SxB, np.float64)
    if it.ndim != 2:
        raise ValueError(f"it_SxB must be [runs, problems], got shape {it.shape}")
    if not budget > 0:
        raise ValueError(f"budget={budget}: must be positive")
    return np.minimum(it, budget).mean(axis=0)


def success(it_SxB, budget: float) -> float:
    """The share of runs that reached the target within the budget."""
    return float(np.mean(np.asarray(it_SxB, np.float64) <= budget))


def ratios(base_SxB, new_SxB, budget: int) -> np.ndarray:
    """Per problem ``[B]``: the baseline's restricted mean over the new method's (> 1: the new
    method needs fewer iterations). Iterations are >= 1 wherever a run reaches its target at
    all; the floor only guards a 0."""
    return restricted_mean(base_SxB, budget) / np.maximum(restricted_mean(new_SxB, budget), 1.0)


def _members(map_id_B, B: int) -> list[np.ndarray]:
    map_id = np.arange(B) if map_id_B is None else np.asarray(map_id_B)
    if map_id.shape != (B,):
        raise ValueError(f"map_id_B must have one entry a problem ({B}), got {map_id.shape}")
    _, inv = np.unique(map_id, return_inverse=True)
    return [np.flatnonzero(inv == m) for m in range(inv.max() + 1)] if B else []


def _resamples(members: list[np.ndarray], S: int, rng: np.random.Generator, n_boot: int):
    """The two-level bootstrap's draws: per resample the problems of maps drawn with
    replacement ``[P]`` and, for every drawn problem, run indices drawn with replacement
    ``[S, P]`` (one draw serves every method: pairs are kept)."""
    for _ in range(n_boot):
        P = np.concatenate([members[m] for m in rng.integers(0, len(members), len(members))])
        yield P, rng.integers(0, S, (S, len(P)))


def _paired(a_SxB, b_SxB, rng, map_id_B, n_boot: int, floor: float) -> dict:
    """Median of ratios and ratio of means of per-problem means of ``a`` over ``b`` (values
    already censored), with their bootstrap intervals."""
    a, b = np.asarray(a_SxB, np.float64), np.asarray(b_SxB, np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"base_SxB {a.shape} and new_SxB {b.shape} must be equal [runs, "
                         "problems]")
    S, B = a.shape
    members = _members(map_id_B, B)
    if B == 0:
        return dict(median=None, ci95=(None, None), maps=0, problems=0, runs=0)

    def both(ma, mb):
        return np.median(ma / np.maximum(mb, floor)), ma.mean() / max(mb.mean(), floor)

    boot = np.empty((n_boot, 2))
    for i, (P, k) in enumerate(_resamples(members, S, rng, n_boot)):
        boot[i] = both(np.take_along_axis(a[:, P], k, 0).mean(0),
                       np.take_along_axis(b[:, P], k, 0).mean(0))
    lo, hi = np.percentile(boot, [2.5, 97.5], axis=0)
    med, rom = both(a.mean(0), b.mean(0))
    return dict(median=float(med), ci95=(float(lo[0]), float(hi[0])),
                ratio_of_means=float(rom), ratio_of_means_ci95=(float(lo[1]), float(hi[1])),
                maps=len(members), problems=int(B), runs=int(S * B))


def speedup(base_SxB, new_SxB, budget: int, rng: np.random.Generator, *, map_id_B=None,
            n_boot: int = 2000) -> Speedup:
    """Baseline over new, per problem the ratio of restricted means, over problems its median,
    with a 95 % two-level bootstrap interval (maps, then runs within each problem; percentile
    method). ``map_id_B`` names each problem's map (default: every problem its own map).

    Returns the median, its interval, the ratio of means and its interval, how many maps,
    problems and runs (per method) they rest on, and both methods' success at the budget."""
    a = np.minimum(np.asarray(base_SxB, np.float64), budget)
    b = np.minimum(np.asarray(new_SxB, np.float64), budget)
    out = _paired(a, b, rng, map_id_B, n_boot, floor=1.0)
    ok = (None, None) if not out["problems"] else (success(base_SxB, budget),
                                                   success(new_SxB, budget))
    return Speedup(**out, success_base=ok[0], success_new=ok[1])


def time_speedup(base_s_SxB, new_s_SxB, base_ok_SxB, new_ok_SxB, rng: np.random.Generator, *,
                 map_id_B=None, n_boot: int = 2000) -> Speedup:
    """``speedup`` in wall time: per run the seconds to the target, or the seconds spent
    before giving up (censored); ``*_ok``: which runs reached it (their shares are the
    successes)."""
    out = _paired(base_s_SxB, new_s_SxB, rng, map_id_B, n_boot, floor=1e-12)
    ok = (None, None) if not out["problems"] else (float(np.mean(base_ok_SxB)),
                                                   float(np.mean(new_ok_SxB)))
    return Speedup(**out, success_base=ok[0], success_new=ok[1])


def estimate(x_SxB, ok_SxB, rng: np.random.Generator, *, map_id_B=None,
             n_boot: int = 2000) -> Estimate:
    """The mean over problems of per-problem means of ``x`` (censored values: iterations at
    the budget, seconds spent), its two-level bootstrap interval, the median over problems,
    and the share of runs ``ok``."""
    x = np.asarray(x_SxB, np.float64)
    if x.ndim != 2:
        raise ValueError(f"x_SxB must be [runs, problems], got shape {x.shape}")
    S, B = x.shape
    if B == 0:
        return Estimate(mean=None, ci95=(None, None), median=None, success=None, problems=0)
    boot = np.array([np.take_along_axis(x[:, P], k, 0).mean() for P, k in
                     _resamples(_members(map_id_B, B), S, rng, n_boot)])
    lo, hi = np.percentile(boot, [2.5, 97.5])
    per = x.mean(0)
    return Estimate(mean=float(per.mean()), ci95=(float(lo), float(hi)),
                    median=float(np.median(per)), success=float(np.mean(ok_SxB)), problems=B)


def seeded_speedups(base_SxB, new_KxSxB: dict, budget: int, rng: np.random.Generator, *,
                    map_id_B=None, n_boot: int = 2000) -> tuple[dict, dict]:
    """``speedup`` for methods each trained from K seeds: ``new_KxSxB[name]`` holds the runs of
    its K models ``[K, S, B]``, every model planned on the baseline's S planner seeds. Per
    problem the baseline's restricted mean over the mean of the K models' restricted means;
    its median over problems, with a three-level bootstrap interval (training seeds drawn with
    replacement, then maps, then runs; one draw of maps and runs serves every method, so the
    pairs are kept), which holds the spread between training seeds as well as problems and
    runs. Returns ``{name: Speedup}`` and ``{(x, y): dict}`` for every ordered pair: the ratio
    of x's median speedup over y's (``ratio``, ``ci95``) and of their logarithms (``log_ratio``,
    ``log_ci95``: the share of y's gain that x keeps), each with its interval from the same
    draws."""
    a = np.minimum(np.asarray(base_SxB, np.float64), budget)
    news = {k: np.minimum(np.asarray(v, np.float64), budget) for k, v in new_KxSxB.items()}
    S, B = a.shape
    for k, v in news.items():
        if v.ndim != 3 or v.shape[1:] != (S, B):
            raise ValueError(f"new_KxSxB[{k!r}] {v.shape}: expected [K, {S}, {B}]")
    members = _members(map_id_B, B)

    def med(ma, mb):
        return np.median(ma / np.maximum(mb, 1.0))

    point = {k: med(a.mean(0), v.mean((0, 1))) for k, v in news.items()}
    boot = {k: np.empty(n_boot) for k in news}
    for i, (P, idx) in enumerate(_resamples(members, S, rng, n_boot)):
        ma = np.take_along_axis(a[:, P], idx, 0).mean(0)
        for k, v in news.items():
            ks = rng.integers(0, len(v), len(v))
            mb = np.take_along_axis(v[ks][:, :, P], idx[None], 1).mean((0, 1))
            boot[k][i] = med(ma, mb)
    out = {}
    for k, v in news.items():
        lo, hi = np.percentile(boot[k], [2.5, 97.5])
        out[k] = Speedup(median=float(point[k]), ci95=(float(lo), float(hi)), maps=len(members),
                         problems=int(B), runs=int(v.shape[0] * S * B),
                         success_base=success(base_SxB, budget),
                         success_new=success(new_KxSxB[k], budget))
    pairs = {}
    for x in news:
        for y in news:
            if x != y:
                lo, hi = np.percentile(boot[x] / boot[y], [2.5, 97.5])
                with np.errstate(divide="ignore", invalid="ignore"):
                    llo, lhi = np.percentile(np.log(boot[x]) / np.log(boot[y]), [2.5, 97.5])
                    lr = np.log(point[x]) / np.log(point[y])
                pairs[(x, y)] = dict(ratio=float(point[x] / point[y]), ci95=(float(lo), float(hi)),
                                     log_ratio=float(lr), log_ci95=(float(llo), float(lhi)))
    return out, pairs
