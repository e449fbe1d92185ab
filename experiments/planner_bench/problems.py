"""The benchmark's problems: start/goal pairs on the fixed map family, with exact optima.

Problem b lies on fixed map ``b % 8`` (``rgm_jax.data.maps.FIXED_MAPS``, most informative first),
so any prefix of the problems mixes the maps. At 64 x 64 the maps, and therefore the problems
for a seed, are the ones the benchmark has always used.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.ndimage

from rgm_jax.data import maps
from rgm_jax.geometry import optimal_cost

MIN_START_GOAL_FRACTION = 0.5  # start and goal at least this fraction of the side apart


def _pairs(name: str, occ: np.ndarray, n: int, rng: np.random.Generator):
    """``n`` start/goal pairs in free cells of one 8-connected component, far apart, solvable."""
    H, W = occ.shape
    labels, _ = scipy.ndimage.label(~occ, structure=np.ones((3, 3)))
    cells = [np.argwhere(r) for r in maps.fixed_regions(name, H, W)]
    min_dist = MIN_START_GOAL_FRACTION * H
    out = []
    for _ in range(200 * n):
        if len(out) == n:
            break
        pts = []
        for c in cells:
            r, col = c[rng.integers(len(c))]
            pts.append(np.array([col, r], np.float64) + rng.uniform(0.1, 0.9, size=2))
        s, g = pts
        if np.hypot(*(g - s)) < min_dist:
            continue
        if labels[int(s[1]), int(s[0])] != labels[int(g[1]), int(g[0])]:
            continue
        cost, _ = optimal_cost(occ, s, g)
        if math.isfinite(cost):
            out.append((s, g, cost))
    if len(out) < n:
        raise RuntimeError(f"map {name}: found only {len(out)} of {n} start/goal pairs")
    return out


def bench_problems(n_problems: int, seed: int = 0, size: int = 64):
    """``n_problems`` problems on ``size`` x ``size`` fixed maps, round-robin over the maps:
    ``(names [P], occ [P, size, size], start [P, 2], goal [P, 2], opt [P])``."""
    fixed = maps.fixed_maps(size)
    per_map = -(-n_problems // len(fixed))
    rng = np.random.default_rng(seed)
    pairs = [_pairs(name, occ, per_map, rng) for name, occ in fixed]
    names, occs, starts, goals, opts = [], [], [], [], []
    for b in range(n_problems):
        m = b % len(fixed)
        s, g, c = pairs[m][b // len(fixed)]
        names.append(fixed[m][0])
        occs.append(fixed[m][1])
        starts.append(s)
        goals.append(g)
        opts.append(c)
    return names, np.stack(occs), np.stack(starts), np.stack(goals), np.asarray(opts)
