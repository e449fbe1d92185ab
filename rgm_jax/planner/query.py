"""The tree's three queries, each exact: the nearest node to a point, the near set of a point
(its first ``k_near`` node ids within a radius), and the node whose path through to the goal is
cheapest.

Under ``cfg.index == "grid"`` each is answered from the bucket grid (``index.py``) where the
3 x 3 block around the query provably holds the answer, and otherwise by a scan of the used
slots, which under ``vmap`` only the rows that need it pay for (``rowwise``; the nearest node
has a batching rule of its own, ``_nearest_used_rule``). ``"scan"`` scans always. Each query
also says whether it fell back (``PlanResult.n_scans``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rgm_jax.planner import index
from rgm_jax.planner.config import PlannerConfig
from rgm_jax.planner.index import Grid
from rgm_jax.planner.rowwise import rowwise
from rgm_jax.planner.tree import INF, Tree, on_used


def argmin(v_N: jax.Array) -> jax.Array:
    """First index of the minimum. Two plain reductions: XLA:CPU's variadic argmin is slower
    (docs/planner.md)."""
    m = jnp.min(v_N)
    return jnp.min(jnp.where(v_N == m, jnp.arange(v_N.shape[0]), v_N.shape[0] - 1))


def _near_set(d2_N: jax.Array, r2: jax.Array, K: int):
    """Up to K node indices with ``d2 <= r2``, lowest index first, without a sort.

    Returns the indices ``[K]`` (N where empty) and how many qualified in all (may exceed K:
    then the set is truncated, and ``n_truncated`` in the result counts it).
    """
    N = d2_N.shape[0]
    csum = index.count_upto(d2_N <= r2)
    idx_K = jnp.searchsorted(csum, jnp.arange(1, K + 1, dtype=jnp.int32), side="left",
                             method="scan_unrolled")
    return jnp.where(jnp.arange(K) < csum[-1], idx_K, N), csum[-1]


def first_min(v_M: jax.Array, ids_M: jax.Array, N: int):
    """Smallest value of ``v_M`` and the lowest node id holding it (N when none is finite)."""
    m = jnp.min(v_M)
    return jnp.min(jnp.where(v_M == m, ids_M, N)), m


def _nearest_scan(fast, x_N, y_N, n, p_2):
    N = x_N.shape[0]
    d2 = jnp.where(jnp.arange(N) < n, (x_N - p_2[0]) ** 2 + (y_N - p_2[1]) ** 2, INF)
    i = argmin(d2)
    return i, d2[i]


def _nearest_grid(grid, p_2, reach, H, W, cfg):
    ids, bx, by, over, margin = index.block(grid, p_2, H, W, cfg, reach)
    i, d2 = first_min((bx - p_2[0]) ** 2 + (by - p_2[1]) ** 2, ids, cfg.max_nodes)
    # Nodes outside the block are at least `margin` away; the slack covers float rounding.
    return i, d2, ~over & (d2 < (margin * (1 - 1e-5)) ** 2)


def nearest(tree: Tree, grid: Grid | None, p_2, need, H, W, cfg: PlannerConfig):
    """Index and squared distance of the nearest node to ``p_2`` (the lowest index on ties),
    and whether the 3 x 3 block could not tell (then, where ``need``, the used slots were
    scanned)."""
    if cfg.index == "scan":
        return (*_nearest_scan(None, tree.x, tree.y, tree.n, p_2), jnp.array(False))
    i, d2, sure = _nearest_grid(grid, p_2, 1, H, W, cfg)

    miss = need & ~sure
    i, d2 = _nearest_used(miss, (i, d2), tree.x, tree.y, tree.n, p_2)
    return i, d2, miss


@jax.custom_batching.custom_vmap
def _nearest_used(need, fast, x_N, y_N, n, p_2):
    """The nearest by a scan of the used slots, where ``need``; else ``fast``."""
    return jax.lax.cond(need, lambda: on_used(
        n, x_N.shape[0], lambda S: _nearest_scan(None, x_N[:S], y_N[:S], n, p_2)), lambda: fast)


@_nearest_used.def_vmap
def _nearest_used_rule(axis_size, in_batched, need, fast, x_N, y_N, n, p_2):
    # Far queries are common (samples in unexplored space): scan every row at once over the
    # used prefix of the fullest row that needs it, in iterations where any row does.
    B = axis_size
    need, fast, x_N, y_N, n, p_2 = jax.tree.map(
        lambda x, b: x if b else jnp.broadcast_to(x, (B,) + jnp.shape(x)),
        (need, fast, x_N, y_N, n, p_2),
        (in_batched[0], in_batched[1], *in_batched[2:]))
    N = x_N.shape[-1]

    def run():
        def on(S):
            return jax.vmap(lambda x, y, m, p: _nearest_scan(None, x[:S], y[:S], m, p))(
                x_N, y_N, n, p_2)
        i, d2 = on_used(jnp.max(jnp.where(need, n, 1)), N, on)
        return jnp.where(need, i, fast[0]), jnp.where(need, d2, fast[1])

    return jax.lax.cond(jnp.any(need), run, lambda: fast), (True, True)


def _near_scan(fast, x_N, y_N, n, p_2, r2):
    N = x_N.shape[0]
    d2 = jnp.where(jnp.arange(N) < n, (x_N - p_2[0]) ** 2 + (y_N - p_2[1]) ** 2, INF)
    return _near_set(d2, r2, fast[0].shape[0])


def near(tree: Tree, grid: Grid | None, p_2, r2, need, H, W, cfg: PlannerConfig):
    """The first K node indices (in index order) within ``sqrt(r2)`` of ``p_2``, padded with N,
    how many qualified in all, and whether the grid could not tell. The grid's answer comes in
    bucket order, which changes nothing downstream: choose-parent breaks ties by the lowest
    index."""
    N, K = cfg.max_nodes, min(cfg.k_near, cfg.max_nodes)
    if cfg.index == "scan":
        return (*_near_scan((jnp.zeros(K),), tree.x, tree.y, tree.n, p_2, r2), jnp.array(False))
    ids, bx, by, over, _ = index.block(grid, p_2, H, W, cfg)
    d2_M = (bx - p_2[0]) ** 2 + (by - p_2[1]) ** 2
    nb_K, count = _near_set(d2_M, r2, K)
    nb_K = jnp.where(nb_K < ids.shape[0], ids[jnp.minimum(nb_K, ids.shape[0] - 1)], N)

    def slow(fast, x_N, y_N, n, p, r2, ids, d2_M, over):
        def on(S):
            nb, c = _near_scan(fast, x_N[:S], y_N[:S], n, p, r2)
            return jnp.where(nb < S, nb, N), c

        # Without an overflow the block holds the whole ball: its K lowest ids are the set.
        lowest = jnp.sort(jnp.where(d2_M <= r2, ids, N))[:K]
        return jax.lax.cond(over, lambda: on_used(n, N, on), lambda: (lowest, fast[1]))

    # More than K in the ball: the set is its K lowest ids, which the block holds unless one
    # of its buckets overflowed; then they may lie anywhere: scan in order.
    scan = need & over
    slow_path = need & (over | (count > K))
    return (*rowwise(slow)(slow_path, (nb_K, count), tree.x, tree.y, tree.n, p_2, r2, ids,
                           d2_M, over), scan)


def _best_goal_scan(fast, cost_N, goal_dist_N):
    via = cost_N + goal_dist_N
    i = argmin(via)
    return i, via[i]


def best_goal(tree: Tree, goal_ids: jax.Array, n_goal: jax.Array, cfg: PlannerConfig):
    """The node whose path through to the goal is cheapest, that cost, and whether the list of
    goal nodes (``goal_ids`` ``[Q]``, ``n_goal`` of them; more than Q: incomplete) was too short
    to tell."""
    if cfg.index == "scan":
        return (*_best_goal_scan(None, tree.cost, tree.goal_dist), jnp.array(False))
    N = cfg.max_nodes
    Q = goal_ids.shape[0]
    g = jnp.minimum(goal_ids, N - 1)
    via = jnp.where(jnp.arange(Q) < n_goal, tree.cost[g] + tree.goal_dist[g], INF)
    i, c = first_min(via, goal_ids, N)
    i = jnp.where(jnp.isfinite(c), i, 0)  # as the scan's argmin over all-inf

    def slow(fast, cost_N, goal_dist_N, n):
        return on_used(n, N, lambda S: _best_goal_scan(None, cost_N[:S], goal_dist_N[:S]))

    scan = n_goal > Q
    return (*rowwise(slow)(scan, (i, c), tree.cost, tree.goal_dist, tree.n), scan)
