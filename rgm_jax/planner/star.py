"""What RRT* adds to an RRT iteration (Karaman and Frazzoli 2011, with OMPL's radius): the near
set of the new node, choose-parent among it, the rewire of it through the new node, and the
exact update of child counts and subtree costs that the rewire needs.

``rrt._iteration`` calls these in that order, between steering the new node and inserting it
(choose-parent, rewire) and after the insertion (the counts and costs).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from rgm_jax.geometry import segments_free
from rgm_jax.planner import query
from rgm_jax.planner.config import PlannerConfig
from rgm_jax.planner.index import Grid
from rgm_jax.planner.rowwise import rowwise
from rgm_jax.planner.tree import INF, Tree, path_costs, relax_subtrees

REWIRE_EPS = 1e-6  # a rewire must gain more than this, so float ties can never close a cycle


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


class Near(NamedTuple):
    """The new node's near set, K slots, as choose-parent and rewire read it."""

    nb_K: jax.Array  # [K] i32, node ids (N - 1 in empty slots: free_K is False there)
    nd_K: jax.Array  # [K] f32, distance to the new node
    free_K: jax.Array  # [K] bool, in the set and its segment to the new node is free
    cost_K: jax.Array  # [K] f32, cost before this iteration
    q_K: jax.Array  # [K] i32, parent before this iteration
    kids_K: jax.Array  # [K] i32, children before this iteration
    count: jax.Array  # [] i32, nodes in the ball in all (> K: truncated)


def near_set(tree: Tree, grid: Grid | None, n_child, occ, x_new, ok, n_checks, n_truncated,
             cfg: PlannerConfig):
    """The near set of ``x_new`` (of a kept node only, ``ok``) with its segments checked; the
    counters with those checks added and a truncated set counted, and whether the grid could
    not tell (``query.near``)."""
    H, W = occ.shape
    N, K = cfg.max_nodes, min(cfg.k_near, cfg.max_nodes)
    if cfg.neighbors == "radius":
        r2 = rewire_radius(tree.n, H, W, cfg) ** 2
    else:
        # The k(n)-th smallest distance would need a sort; the k-nearest variant takes the
        # ball of the step instead and keeps the nearest k(n) of the K collected.
        r2 = jnp.float32(cfg.step**2)
    nb_K, count, scan_near = query.near(tree, grid, x_new, r2, ok, H, W, cfg)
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
    free_K = in_set & segments_free(occ, p_K, jnp.broadcast_to(x_new, (K, 2)), cfg.max_segment)
    n_checks += jnp.sum(in_set).astype(jnp.int32)
    cost_K = tree.cost[nb]
    q_K, kids_K = tree.parent[nb], n_child[nb]  # old parents, children
    near = Near(nb_K=nb, nd_K=nd_K, free_K=free_K, cost_K=cost_K, q_K=q_K, kids_K=kids_K,
                count=count)
    return near, n_checks, n_truncated, scan_near


def choose_parent(tree: Tree, near: Near, i_near, e_near, cfg: PlannerConfig):
    """The new node's parent and edge: the cheapest collision-free near node (the lowest index
    on ties, so the order of the near set does not matter), else the nearest; and its cost."""
    N = cfg.max_nodes
    via_K = jnp.where(near.free_K, near.cost_K + near.nd_K, INF)
    p_best, via_best = query.first_min(via_K, near.nb_K, N)
    j = query.argmin(jnp.where(near.nb_K == p_best, via_K, INF))
    better = via_best < tree.cost[i_near] + e_near
    parent_new = jnp.where(better, near.nb_K[j], i_near)
    edge_new = jnp.where(better, near.nd_K[j], e_near)
    return parent_new, edge_new, tree.cost[parent_new] + edge_new


class Rewired(NamedTuple):
    """What the rewire changed, as the child counts and the cost update read it."""

    rewire_K: jax.Array  # [K] bool, near nodes that now hang from the new node
    nb_drop: jax.Array  # [K] i32, their ids, N (out of bounds: dropped by a scatter) elsewhere
    subtree: jax.Array  # [] bool, a rewired node has descendants


def rewire(tree: Tree, near: Near, c_new, ok, cfg: PlannerConfig):
    """Rewire: near nodes that are cheaper through the new node (slot ``tree.n``) hang from it.
    Returns which, ``ok`` (unchanged in value) and the parent and edge buffers."""
    # The writes below must come after every read above, or XLA keeps the old buffers
    # alive by copying them whole each iteration: make the slot and the rewired set
    # depend on the reads (the test is always true, but the compiler cannot know).
    read = ((jnp.min(near.nd_K) > -1.0) & (jnp.min(near.cost_K) > -INF) & (near.count >= 0)
            & (jnp.min(near.q_K) >= 0) & (jnp.min(near.kids_K) >= 0))
    rewire_K = near.free_K & (c_new + near.nd_K < near.cost_K - REWIRE_EPS) & read
    nb_drop = jnp.where(rewire_K, near.nb_K, cfg.max_nodes)
    ok &= read
    parent = tree.parent.at[nb_drop].set(tree.n, mode="drop")
    edge = tree.edge.at[nb_drop].set(near.nd_K, mode="drop")
    subtree = jnp.any(rewire_K & (near.kids_K > 0))
    return Rewired(rewire_K, nb_drop, subtree), ok, parent, edge


def count_children(n_child, rw: Rewired, near: Near, ok, parent_new, slot, cfg: PlannerConfig):
    """Children per node after the rewire: the rewired leave their old parents for the new
    node, which its parent gains."""
    N = cfg.max_nodes
    n_child = n_child.at[jnp.where(rw.rewire_K, near.q_K, N)].add(-1, mode="drop")
    n_child = n_child.at[jnp.where(ok, parent_new, N)].add(1, mode="drop")
    return n_child.at[slot].set(jnp.sum(rw.rewire_K).astype(jnp.int32), mode="drop")


def rewired_costs(tree: Tree, rw: Rewired, near: Near, c_new, n_used, cfg: PlannerConfig):
    """A rewire lowers the cost of the whole subtree below it, exactly. Rewired leaves (most
    rewires) take cost(new) + edge directly; the whole-tree doubling runs only when a rewired
    node has descendants."""
    cost = tree.cost.at[rw.nb_drop].set(c_new + near.nd_K, mode="drop")
    if cfg.cost_update == "doubling":
        cost = _subtree_costs(rw.subtree, cost, tree.parent, tree.edge, n_used)
    else:
        fresh = jnp.zeros((cfg.max_nodes,), bool).at[rw.nb_drop].set(True, mode="drop")
        cost = relax_subtrees(tree.parent, tree.edge, cost, fresh)
    return tree.replace(cost=cost)


# Costs after a rewire that moved a subtree (``need``): the whole-tree doubling, which under
# vmap only the problems that need it pay, one at a time.
_subtree_costs = rowwise(lambda cost, parent, edge, n: path_costs(parent, edge, True, n))
