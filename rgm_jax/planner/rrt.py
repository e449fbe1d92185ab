"""One planning problem, start to finish, as a pure function: RRT, RRT*, HRRT*, Informed RRT*.

``plan_one`` runs a static number of iterations in record chunks (``record``, a ``fori_loop``
of iterations), so ``vmap`` over problems and seeds is free; a problem that is ``done``
(``stop_at_first``, ``stop_at_target``) or whose buffer is full simply stops changing. When
runs can stop early the chunks run in a while loop that ends once every run vmapped together
is done; ``batch.py``
drives ``start_run`` / ``record`` / ``finish`` itself to refill the slots of runs that are
over. ``plan_batch`` in ``batch.py`` is the checked entry point.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from rgm_jax.geometry import point_free, segment_free, segments_free
from rgm_jax.planner import index, sampling
from rgm_jax.planner.config import PlannerConfig
from rgm_jax.planner.rowwise import rowwise
from rgm_jax.planner.tree import Tree, empty_tree, extract_path, on_used, path_costs, relax_subtrees

INF = jnp.float32(jnp.inf)
# hit_iter of a run that stopped early (stop_at_first, stop_at_target) before it came within
# that target: whether it would have within the budget is not known (-1 says it never did).
UNKNOWN = -2
REWIRE_EPS = 1e-6  # a rewire must gain more than this, so float ties can never close a cycle


@struct.dataclass
class PlanResult:
    """What one run returns (leading batch axes added by ``plan_batch``)."""

    success: jax.Array  # [] bool, a path start -> goal was found
    cost: jax.Array  # [] f32, best path length (inf without a path)
    path: jax.Array  # [P, 2] f32, the best path, padded with the goal (P = max_path or N + 1)
    path_len: jax.Array  # [] i32, points on the path (0 without one; > P: ``path`` is cut)
    first_iter: jax.Array  # [] i32, iterations done when the first path appeared (-1: never)
    first_cost: jax.Array  # [] f32, cost of the first path (inf: never)
    cost_curve: jax.Array  # [iterations // record_every] f32, best cost after each record (NaN:
    #                        a record the run did not make, as it stopped before its end)
    hit_iter: jax.Array  # [len(target_ratios)] i32, first iteration with cost <= r * optimum
    #                      (-1: not within the budget; UNKNOWN: the run stopped before it did)
    done_iter: jax.Array  # [] i32, iteration at which the run stopped (iterations if it ran out)
    nodes: jax.Array  # [] i32, tree nodes used
    n_checks: jax.Array  # [] i32, segment collision checks made
    n_truncated: jax.Array  # [] i32, iterations whose near ball held more than k_near nodes
    n_scans: jax.Array  # [3] i32, nearest / near-set / best-goal queries the grid could not
    #                     answer, answered by a scan of the used slots
    tree: Tree | None  # the final tree (None unless config.keep_tree)


@struct.dataclass
class _State:
    tree: Tree
    grid: index.Grid | None  # the bucket grid over the tree's nodes (None: cfg.index "scan")
    goal_ids: jax.Array  # [Q] i32, nodes that connect to the goal, in index order
    n_goal: jax.Array  # [] i32, how many (> Q: the list is incomplete, scan the buffer)
    best_cost: jax.Array
    best_node: jax.Array
    first_iter: jax.Array
    first_cost: jax.Array
    hit_iter: jax.Array
    done_iter: jax.Array
    n_checks: jax.Array
    n_truncated: jax.Array
    n_scans: jax.Array
    # [N] i32, children per node (None without rewiring): a rewire of leaves only sets their
    # costs directly, and only a rewired subtree needs the whole-tree update
    n_child: jax.Array | None = None


def _within(cost, opt_cost, ratios) -> jax.Array:
    """Whether ``cost <= r * opt_cost`` for each ratio ``r``, in float32; an unknown optimum
    (inf) has no targets (``inf <= r * inf`` would count as one)."""
    return jnp.isfinite(opt_cost) & (cost <= jnp.asarray(ratios, jnp.float32) * opt_cost)


def _stops(best_cost, opt_cost, cfg: PlannerConfig) -> jax.Array:
    """Whether a run with this best cost is done: a path under ``stop_at_first``, the target
    under ``stop_at_target`` (the product of ``hit_iter``'s, so the stop is that hit)."""
    stop = jnp.isfinite(best_cost) & cfg.stop_at_first
    if cfg.stop_at_target is not None:
        stop |= _within(best_cost, opt_cost, (cfg.stop_at_target,))[0]
    return stop


def rewire_radius(n: jax.Array, H: int, W: int, cfg: PlannerConfig) -> jax.Array:
    """OMPL's RRT* radius ``min(range, r_rrt (log c / c)^(1/2))``, c = nodes + 1, in 2-D.

    ``r_rrt = rewire_factor * (2 (1 + 1/d) mu / zeta_d)^(1/d)`` (Karaman and Frazzoli 2011), with
    mu the measure of the whole space (OMPL's ``getSpaceMeasure``) and zeta_2 = pi.
    """
    r_rrt = cfg.rewire_factor * math.sqrt(2 * (1 + 1 / 2) * (H * W) / math.pi)
    c = (n + 1).astype(jnp.float32)
    return jnp.minimum(cfg.step, r_rrt * jnp.sqrt(jnp.log(c) / c))


def knn_count(n: jax.Array, cfg: PlannerConfig) -> jax.Array:
    """OMPL's k-nearest count ``ceil(k_rrt log c)``, k_rrt = rewire_factor 2^(d+1) e (1 + 1/d)."""
    k_rrt = cfg.rewire_factor * (2**3) * math.e * (1 + 1 / 2)
    c = (n + 1).astype(jnp.float32)
    return jnp.ceil(k_rrt * jnp.log(c)).astype(jnp.int32)


# Common random numbers: each iteration's uniforms come from four streams, one key each, so
# that every algorithm run with the same key sees the same goal-bias coins and the same uniform
# base samples (HRRT* with heuristic_prob 0 is RRT* bit for bit; Informed RRT* grows RRT*'s
# tree until its first path) and the comparisons between them are paired. Per iteration:
# [goal coin, heuristic coin | base point (2) | informed tries (2 T) | heuristic cell, offset (3)].
STREAMS = ("coins", "base", "informed", "heuristic")


def _stream_widths(cfg: PlannerConfig) -> tuple[int, int, int, int]:
    return 2, 2, 2 * cfg.informed_tries if cfg.informed else 0, 3 if cfg.uses_heuristic else 0


def n_uniforms(cfg: PlannerConfig) -> int:
    """Uniforms one iteration draws (the four streams' widths summed)."""
    return sum(_stream_widths(cfg))


def draw_uniforms(key: jax.Array, n: int, cfg: PlannerConfig) -> jax.Array:
    """``[n, n_uniforms(cfg)]`` uniforms for ``n`` iterations, stream by stream: stream j's
    values depend on (key, j, n) only, not on which other streams the algorithm uses."""
    ks = jax.random.split(key, len(STREAMS))
    parts = [jax.random.uniform(k, (n, w)) for k, w in zip(ks, _stream_widths(cfg), strict=True)
             if w]
    return jnp.concatenate(parts, axis=1)


def trusts_heuristic(t, first_iter, fallback_after: int) -> jax.Array:
    """Whether iteration ``t`` (0-based) may sample the heuristic under ``fallback_after``:
    before that iteration always, from it on only in a run that had a path when it began.

    Stateless: ``first_iter`` counts the iterations done when the first path appeared (0: the
    start already reached the goal; -1: none yet), so a path found in iteration
    ``fallback_after - 1`` has ``first_iter == fallback_after`` and keeps the heuristic, and
    one found later cannot bring it back.
    """
    return (t < fallback_after) | ((first_iter >= 0) & (first_iter <= fallback_after))


def _sample(u: jax.Array, t, state: _State, start, goal, cdf, H, W, cfg: PlannerConfig):
    """Iteration ``t``'s sample from its uniforms ``u``. Which sampler is used only selects
    among values drawn regardless, so the streams stay paired across algorithms (STREAMS)."""
    u_goal, u_heur = u[0], u[1]
    u_base = u[2:4]
    n_tries = _stream_widths(cfg)[2]
    if cfg.informed:
        x = sampling.informed(u_base, u[4:4 + n_tries], start, goal, state.best_cost, H, W)
    else:
        x = sampling.uniform(u_base, H, W)
    if cfg.uses_heuristic:
        x_h = sampling.from_cdf(u[4 + n_tries:7 + n_tries], cdf, H, W)
        # The paper: heuristic when P(i) > P_h, i.e. with probability heuristic_prob = 1 - P_h.
        use_h = (u_heur < cfg.heuristic_prob) & (cdf[-1] > 0)
        if cfg.informed:
            # Once a path exists, a heuristic sample outside the informed set cannot improve it.
            has = jnp.isfinite(state.best_cost)
            use_h &= ~has | sampling.in_ellipse(x_h, start, goal, state.best_cost)
        if cfg.fallback_after is not None:  # in Python: without the rule the program is unchanged
            use_h &= trusts_heuristic(t, state.first_iter, cfg.fallback_after)
        x = jnp.where(use_h, x_h, x)
    return jnp.where(u_goal < cfg.goal_bias, goal, x)


def _argmin(v_N: jax.Array) -> jax.Array:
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


def _first_min(v_M: jax.Array, ids_M: jax.Array, N: int):
    """Smallest value of ``v_M`` and the lowest node id holding it (N when none is finite)."""
    m = jnp.min(v_M)
    return jnp.min(jnp.where(v_M == m, ids_M, N)), m


def _nearest_scan(fast, x_N, y_N, n, p_2):
    N = x_N.shape[0]
    d2 = jnp.where(jnp.arange(N) < n, (x_N - p_2[0]) ** 2 + (y_N - p_2[1]) ** 2, INF)
    i = _argmin(d2)
    return i, d2[i]


def _nearest_grid(grid, p_2, reach, H, W, cfg):
    ids, bx, by, over, margin = index.block(grid, p_2, H, W, cfg, reach)
    i, d2 = _first_min((bx - p_2[0]) ** 2 + (by - p_2[1]) ** 2, ids, cfg.max_nodes)
    # Nodes outside the block are at least `margin` away; the slack covers float rounding.
    return i, d2, ~over & (d2 < (margin * (1 - 1e-5)) ** 2)


def _nearest(state: _State, p_2, need, H, W, cfg: PlannerConfig):
    """Index and squared distance of the nearest node to ``p_2`` (the lowest index on ties),
    and whether the 3 x 3 block could not tell (then the used slots were scanned)."""
    tree = state.tree
    if cfg.index == "scan":
        return (*_nearest_scan(None, tree.x, tree.y, tree.n, p_2), jnp.array(False))
    i, d2, sure = _nearest_grid(state.grid, p_2, 1, H, W, cfg)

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


def _near(state: _State, p_2, r2, need, H, W, cfg: PlannerConfig):
    """The first K node indices (in index order) within ``sqrt(r2)`` of ``p_2``, padded with N,
    how many qualified in all, and whether the grid could not tell. The grid's answer comes in
    bucket order, which changes nothing downstream: choose-parent breaks ties by the lowest
    index."""
    tree = state.tree
    N, K = cfg.max_nodes, min(cfg.k_near, cfg.max_nodes)
    if cfg.index == "scan":
        return (*_near_scan((jnp.zeros(K),), tree.x, tree.y, tree.n, p_2, r2), jnp.array(False))
    ids, bx, by, over, _ = index.block(state.grid, p_2, H, W, cfg)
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
    i = _argmin(via)
    return i, via[i]


def _best_goal(state: _State, tree: Tree, cfg: PlannerConfig):
    """The node whose path through to the goal is cheapest, that cost, and whether the list of
    goal nodes was too short to tell."""
    if cfg.index == "scan":
        return (*_best_goal_scan(None, tree.cost, tree.goal_dist), jnp.array(False))
    N = cfg.max_nodes
    Q = state.goal_ids.shape[0]
    g = jnp.minimum(state.goal_ids, N - 1)
    via = jnp.where(jnp.arange(Q) < state.n_goal, tree.cost[g] + tree.goal_dist[g], INF)
    i, c = _first_min(via, state.goal_ids, N)
    i = jnp.where(jnp.isfinite(c), i, 0)  # as the scan's argmin over all-inf

    def slow(fast, cost_N, goal_dist_N, n):
        return on_used(n, N, lambda S: _best_goal_scan(None, cost_N[:S], goal_dist_N[:S]))

    scan = state.n_goal > Q
    return (*rowwise(slow)(scan, (i, c), tree.cost, tree.goal_dist, tree.n), scan)


def _iteration(state: _State, t, occ, start, goal, cdf, opt_cost, u, cfg: PlannerConfig):
    """Iteration ``t`` (0-based) with its uniforms ``u`` ``[n_uniforms(cfg)]``."""
    H, W = occ.shape
    N, K = cfg.max_nodes, min(cfg.k_near, cfg.max_nodes)
    L = cfg.max_segment
    tree = state.tree
    active = (state.done_iter < 0) & (tree.n < N)

    x_rand = _sample(u, t, state, start, goal, cdf, H, W, cfg)
    i_near, d2_near, scan_nearest = _nearest(state, x_rand, active, H, W, cfg)
    scan_near = scan_goal = jnp.array(False)
    i_near = jnp.minimum(i_near, N - 1)  # an inactive run's grid answer may be empty
    x_near = jnp.stack([tree.x[i_near], tree.y[i_near]])
    dist = jnp.sqrt(d2_near)
    x_new = x_near + (x_rand - x_near) * jnp.minimum(1.0, cfg.step / jnp.maximum(dist, 1e-12))
    tried = active & (dist > 1e-6) & point_free(occ, x_new)
    ok = tried & segment_free(occ, x_near, x_new, L)
    n_checks = state.n_checks + tried.astype(jnp.int32)
    n_truncated = state.n_truncated

    e_near = jnp.linalg.norm(x_new - x_near)
    parent_new, edge_new = i_near, e_near
    parent, edge = tree.parent, tree.edge
    if cfg.rewires:
        if cfg.neighbors == "radius":
            r2 = rewire_radius(tree.n, H, W, cfg) ** 2
        else:
            # The k(n)-th smallest distance would need a sort; the k-nearest variant takes the
            # ball of the step instead and keeps the nearest k(n) of the K collected.
            r2 = jnp.float32(cfg.step**2)
        nb_K, count, scan_near = _near(state, x_new, r2, ok, H, W, cfg)
        n_truncated += (ok & (count > K)).astype(jnp.int32)
        valid = nb_K < N
        nb = jnp.minimum(nb_K, N - 1)
        nx_K, ny_K = tree.x[nb], tree.y[nb]
        nd_K = jnp.sqrt((nx_K - x_new[0]) ** 2 + (ny_K - x_new[1]) ** 2)
        in_set = valid & ok
        if cfg.neighbors == "knn":
            rank = jnp.sum(nd_K[None, :] < nd_K[:, None], axis=1)
            in_set &= rank < knn_count(tree.n, cfg)
        p_K = jnp.stack([nx_K, ny_K], axis=-1)
        free_K = in_set & segments_free(occ, p_K, jnp.broadcast_to(x_new, (K, 2)), L)
        n_checks += jnp.sum(in_set).astype(jnp.int32)
        cost_K = tree.cost[nb]
        q_K, kids_K = parent[nb], state.n_child[nb]  # old parents, children
        # Choose parent: the cheapest collision-free near node (the lowest index on ties, so
        # the order of the near set does not matter), else the nearest.
        via_K = jnp.where(free_K, cost_K + nd_K, INF)
        p_best, via_best = _first_min(via_K, nb, N)
        j = _argmin(jnp.where(nb == p_best, via_K, INF))
        better = via_best < tree.cost[i_near] + e_near
        parent_new = jnp.where(better, nb[j], i_near)
        edge_new = jnp.where(better, nd_K[j], e_near)
        c_new = tree.cost[parent_new] + edge_new
        # Rewire: near nodes that are cheaper through x_new hang from it.
        # The writes below must come after every read above, or XLA keeps the old buffers
        # alive by copying them whole each iteration: make the slot and the rewired set
        # depend on the reads (the test is always true, but the compiler cannot know).
        read = ((jnp.min(nd_K) > -1.0) & (jnp.min(cost_K) > -INF) & (count >= 0)
                & (jnp.min(q_K) >= 0) & (jnp.min(kids_K) >= 0))
        rewire_K = free_K & (c_new + nd_K < cost_K - REWIRE_EPS) & read
        nb_drop = jnp.where(rewire_K, nb, N)  # out of bounds: dropped by the scatter
        ok &= read
        parent = parent.at[nb_drop].set(tree.n, mode="drop")
        edge = edge.at[nb_drop].set(nd_K, mode="drop")
        subtree = jnp.any(rewire_K & (kids_K > 0))  # a rewired node with descendants
    slot = jnp.where(ok, tree.n, N)
    n_used = tree.n + ok.astype(jnp.int32)
    parent = parent.at[slot].set(parent_new, mode="drop")
    edge = edge.at[slot].set(edge_new, mode="drop")
    px = tree.x.at[slot].set(x_new[0], mode="drop")
    py = tree.y.at[slot].set(x_new[1], mode="drop")
    cost = tree.cost.at[slot].set(tree.cost[parent_new] + edge_new, mode="drop")
    n_child = state.n_child
    if cfg.rewires:
        n_child = n_child.at[jnp.where(rewire_K, q_K, N)].add(-1, mode="drop")
        n_child = n_child.at[jnp.where(ok, parent_new, N)].add(1, mode="drop")
        n_child = n_child.at[slot].set(jnp.sum(rewire_K).astype(jnp.int32), mode="drop")
        # A rewire lowers the cost of the whole subtree below it, exactly. Rewired leaves
        # (most rewires) take cost(new) + edge directly; the whole-tree doubling runs only
        # when a rewired node has descendants.
        cost = cost.at[nb_drop].set(c_new + nd_K, mode="drop")
        if cfg.cost_update == "doubling":
            cost = _subtree_costs(subtree, cost, parent, edge, n_used)
        else:
            fresh = jnp.zeros((N,), bool).at[nb_drop].set(True, mode="drop")
            cost = relax_subtrees(parent, edge, cost, fresh)

    g_dist = jnp.linalg.norm(goal - x_new)
    near_goal = ok & (g_dist <= cfg.goal_radius)
    goal_free = near_goal & segment_free(occ, x_new, goal, L)
    n_checks += near_goal.astype(jnp.int32)
    goal_dist = tree.goal_dist.at[slot].set(jnp.where(goal_free, g_dist, INF), mode="drop")
    n = tree.n + ok.astype(jnp.int32)
    new_tree = Tree(x=px, y=py, parent=parent, edge=edge, cost=cost, goal_dist=goal_dist, n=n)
    grid = state.grid
    if cfg.index == "grid":
        grid = index.insert(grid, ok, tree.n, x_new, H, W, cfg)
    Q = state.goal_ids.shape[0]
    goal_ids = state.goal_ids.at[jnp.where(goal_free & (state.n_goal < Q), state.n_goal, Q)].set(
        tree.n, mode="drop")
    n_goal = state.n_goal + goal_free.astype(jnp.int32)
    tree = new_tree
    state = state.replace(grid=grid, goal_ids=goal_ids, n_goal=n_goal)

    if cfg.rewires:
        best_node, best_cost, scan_goal = _best_goal(state, tree, cfg)
    else:  # costs never change without rewiring: only the new node can improve the best
        c_goal = jnp.where(goal_free, cost[jnp.minimum(slot, N - 1)] + g_dist, INF)
        better = c_goal < state.best_cost
        best_cost = jnp.where(better, c_goal, state.best_cost)
        best_node = jnp.where(better, slot, state.best_node)
    found = jnp.isfinite(best_cost)
    it = t + 1  # iterations done
    first_now = found & (state.first_iter < 0)
    first_iter = jnp.where(first_now, it, state.first_iter)
    first_cost = jnp.where(first_now, best_cost, state.first_cost)
    hit_iter = jnp.where(_within(best_cost, opt_cost, cfg.target_ratios) & (state.hit_iter < 0),
                         it, state.hit_iter)
    done_iter = jnp.where((state.done_iter < 0) & _stops(best_cost, opt_cost, cfg), it,
                          state.done_iter)
    return _State(
        tree=tree,
        grid=grid,
        goal_ids=goal_ids,
        n_goal=n_goal,
        best_cost=best_cost,
        best_node=best_node,
        first_iter=first_iter,
        first_cost=first_cost,
        hit_iter=hit_iter,
        done_iter=done_iter,
        n_checks=n_checks,
        n_truncated=n_truncated,
        n_scans=state.n_scans + jnp.stack([scan_nearest, scan_near, scan_goal & active]).astype(
            jnp.int32),
        n_child=n_child,
    )


# Costs after a rewire that moved a subtree (``need``): the whole-tree doubling, which under
# vmap only the problems that need it pay, one at a time.
_subtree_costs = rowwise(lambda cost, parent, edge, n: path_costs(parent, edge, True, n))


def _goal_cap(H: int, W: int, cfg: PlannerConfig) -> int:
    """Goal-connected nodes kept in a list (more: the best goal node is found by a scan)."""
    return index.dims(H, W, cfg)[2] if cfg.index == "grid" else 1


def init_state(start_2: jax.Array, H: int, W: int, cfg: PlannerConfig) -> _State:
    """The state before the first iteration: the root alone."""
    R = len(cfg.target_ratios)
    return _State(
        tree=empty_tree(start_2, cfg.max_nodes),
        grid=index.empty_grid(start_2, H, W, cfg) if cfg.index == "grid" else None,
        goal_ids=jnp.full((_goal_cap(H, W, cfg),), cfg.max_nodes, jnp.int32),
        n_goal=jnp.array(0, jnp.int32),
        best_cost=INF,
        best_node=jnp.array(0, jnp.int32),
        first_iter=jnp.array(-1, jnp.int32),
        first_cost=INF,
        hit_iter=jnp.full((R,), -1, jnp.int32),
        done_iter=jnp.array(-1, jnp.int32),
        n_checks=jnp.array(0, jnp.int32),
        n_truncated=jnp.array(0, jnp.int32),
        n_scans=jnp.zeros((3,), jnp.int32),
        n_child=jnp.zeros((cfg.max_nodes,), jnp.int32) if cfg.rewires else None,
    )


@struct.dataclass
class Problem:
    """What one run plans on, ready for the iterations (``problem`` builds it)."""

    occ: jax.Array  # [H, W] bool
    start: jax.Array  # [2] f32
    goal: jax.Array  # [2] f32
    cdf: jax.Array  # [H W] f32, the heuristic's sampling distribution ([1] without one)
    opt_cost: jax.Array  # [] f32, inf when unknown


@struct.dataclass
class Run:
    """A run between record chunks: its state, the best cost after each chunk so far, and how
    many chunks it has done."""

    state: _State
    curve: jax.Array  # [iterations // record_every] f32 (inf: not yet recorded)
    r: jax.Array  # [] i32


def problem(occ_HxW, start_2, goal_2, heuristic_HxW, opt_cost, cfg: PlannerConfig) -> Problem:
    if cfg.uses_heuristic:
        if heuristic_HxW is None:
            raise ValueError(f"algorithm {cfg.algorithm!r} needs a heuristic")
        cdf = sampling.heuristic_cdf(sampling.heuristic_weights(
            heuristic_HxW, occ_HxW, cfg.heuristic_mode, cfg.heuristic_threshold))
    else:
        cdf = jnp.zeros((1,), jnp.float32)
    return Problem(occ=occ_HxW, start=start_2.astype(jnp.float32),
                   goal=goal_2.astype(jnp.float32), cdf=cdf,
                   opt_cost=jnp.asarray(opt_cost, jnp.float32))


def _root_at_goal(state: _State, p: Problem, cfg: PlannerConfig) -> _State:
    """A start that already connects to the goal (within ``goal_radius``, free segment) is a
    path before the first iteration: the root is a goal node, found at iteration 0."""
    N = cfg.max_nodes
    g = jnp.linalg.norm(p.goal - p.start)
    ok = (g <= cfg.goal_radius) & segment_free(p.occ, p.start, p.goal, cfg.max_segment)
    c = jnp.where(ok, g, INF)
    return state.replace(
        tree=state.tree.replace(goal_dist=state.tree.goal_dist.at[0].set(c)),
        goal_ids=state.goal_ids.at[0].set(jnp.where(ok, 0, N)),
        n_goal=ok.astype(jnp.int32), best_cost=c,
        first_iter=jnp.where(ok, 0, -1).astype(jnp.int32), first_cost=c,
        hit_iter=jnp.where(_within(c, p.opt_cost, cfg.target_ratios), 0, -1).astype(jnp.int32),
        done_iter=jnp.where(_stops(c, p.opt_cost, cfg), 0, -1).astype(jnp.int32))


def start_run(p: Problem, cfg: PlannerConfig) -> Run:
    H, W = p.occ.shape
    return Run(state=_root_at_goal(init_state(p.start, H, W, cfg), p, cfg),
               curve=jnp.full((cfg.iterations // cfg.record_every,), INF), r=jnp.array(0))


def record(run: Run, p: Problem, key: jax.Array, cfg: PlannerConfig) -> Run:
    """The run's next record chunk: ``record_every`` iterations, then its best cost."""
    c = run.r
    # One draw for the whole chunk: record c's randomness depends on (key, c) only.
    u_IxU = draw_uniforms(jax.random.fold_in(key, c), cfg.record_every, cfg)

    def body(i, s):
        return _iteration(s, c * cfg.record_every + i, p.occ, p.start, p.goal, p.cdf,
                          p.opt_cost, u_IxU[i], cfg)

    state = jax.lax.fori_loop(0, cfg.record_every, body, run.state)
    return Run(state=state, curve=run.curve.at[c].set(state.best_cost), r=c + 1)


def run_over(run: Run, cfg: PlannerConfig) -> jax.Array:
    """Whether the run has nothing left to do: its budget is spent, or it stopped early
    (``stop_at_first``, ``stop_at_target``)."""
    return (run.r >= cfg.iterations // cfg.record_every) | (run.state.done_iter >= 0)


def finish(run: Run, p: Problem, cfg: PlannerConfig) -> PlanResult:
    state = run.state
    # A run that stopped early did not make its later records and cannot tell whether it
    # would have reached the targets it had not: say so rather than fill them in. Record c is
    # the best cost after (c + 1) record_every iterations, so the record of the chunk the run
    # stopped in is not made either.
    early = (state.done_iter >= 0) & (state.done_iter < cfg.iterations)
    upto = jnp.where(early, state.done_iter, cfg.iterations)
    made = (jnp.arange(run.curve.shape[0]) + 1) * cfg.record_every <= upto
    curve = jnp.where(made, run.curve, jnp.nan)
    hit_iter = jnp.where(early & (state.hit_iter < 0), UNKNOWN, state.hit_iter)
    found = jnp.isfinite(state.best_cost)
    path, path_len = extract_path(state.tree, state.best_node, p.goal, found, cfg.max_path)
    return PlanResult(
        success=found,
        cost=state.best_cost,
        path=path,
        path_len=path_len,
        first_iter=state.first_iter,
        first_cost=state.first_cost,
        cost_curve=curve,
        hit_iter=hit_iter,
        done_iter=jnp.where(state.done_iter < 0, cfg.iterations, state.done_iter),
        nodes=state.tree.n,
        n_checks=state.n_checks,
        n_truncated=state.n_truncated,
        n_scans=state.n_scans,
        tree=state.tree if cfg.keep_tree else None,
    )


def plan_one(
    occ_HxW: jax.Array,
    start_2: jax.Array,
    goal_2: jax.Array,
    heuristic_HxW: jax.Array | None,
    key: jax.Array,
    opt_cost: jax.Array,
    cfg: PlannerConfig,
) -> PlanResult:
    """Plan on one grid. ``heuristic_HxW`` must already be at the grid's resolution (or None).

    ``opt_cost`` (inf when unknown) sets the targets of ``hit_iter``. Pure: jit and vmap freely.
    """
    return plan_problem(problem(occ_HxW, start_2, goal_2, heuristic_HxW, opt_cost, cfg), key, cfg)


def plan_problem(p: Problem, key: jax.Array, cfg: PlannerConfig) -> PlanResult:
    """``plan_one`` on a ``Problem`` already built."""
    run = start_run(p, cfg)
    if cfg.stops_early:
        # Runs that stop early (at their first path, as RRT ground truth, or at a target)
        # leave the loop once every run vmapped beside them is done (``batch.py`` refills
        # their slots instead).
        run = jax.lax.while_loop(lambda r: ~run_over(r, cfg), lambda r: record(r, p, key, cfg),
                                 run)
    else:
        run = jax.lax.fori_loop(0, cfg.iterations // cfg.record_every,
                                lambda _, r: record(r, p, key, cfg), run)
    return finish(run, p, cfg)
