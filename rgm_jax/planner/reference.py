"""A plain NumPy RRT* for one problem: the independent reference, and a readable spec.

Nothing here is batched or compiled: one Python loop over iterations, distances to all nodes
vectorised, every collision check exact (``geometry.segments_free_np``, float64). It follows
the same rules as ``rgm_jax.planner.rrt`` so the two can be compared at equal iterations:

* sample: the goal itself with probability ``goal_bias``, else uniform in ``[0, W) x [0, H)``;
* extend: from the nearest node towards the sample by at most ``step`` (OMPL's range); the new
  point must lie in a free cell and the segment from the nearest node must be free;
* near set: every node within ``r = min(step, rewire_factor * sqrt(3 H W / pi) *
  sqrt(log(c) / c))``, ``c = nodes + 1`` (``star.rewire_radius``, OMPL's rule in 2-D) -- all of
  them, no cap (the jnp planner keeps at most ``k_near``);
* choose parent: the cheapest collision-free node of the near set, else the nearest;
* rewire: near nodes that get cheaper through the new node hang from it; the costs of their
  whole subtrees are recomputed exactly by walking the children lists;
* goal: a new node within ``goal_radius`` of the goal whose straight hop to the goal is free
  connects to it; the best path is ``min(cost[i] + |x_i - goal|)`` over connected nodes, so a
  path always ends exactly at the goal.

Textbook RRT* also offers the nearest node a rewire when it lies in the ball; so do this
reference and the jnp planner (``star.rewire`` tries every node of the near set, the nearest
among them unless ``k_near`` truncated the set).
"""

from __future__ import annotations

import math
import time

import numpy as np

from rgm_jax.geometry import segments_free_np

REWIRE_EPS = 1e-6  # a rewire must gain more than this (as in the jnp planner)


def rewire_radius(n_nodes: int, H: int, W: int, step: float, rewire_factor: float) -> float:
    """``min(step, r_rrt sqrt(log c / c))``, ``c = n_nodes + 1``, as ``star.rewire_radius``."""
    r_rrt = rewire_factor * math.sqrt(2 * (1 + 1 / 2) * (H * W) / math.pi)
    c = n_nodes + 1
    return min(step, r_rrt * math.sqrt(math.log(c) / c))


def _cell_free(occ: np.ndarray, p: np.ndarray) -> bool:
    H, W = occ.shape
    if not (0.0 <= p[0] < W and 0.0 <= p[1] < H):
        return False
    return not occ[int(p[1]), int(p[0])]


def rrt_star_numpy(
    occ: np.ndarray,
    start,
    goal,
    iterations: int,
    step: float,
    goal_radius: float,
    goal_bias: float,
    rewire_factor: float,
    seed: int,
    *,
    record_every: int = 100,
    max_nodes: int | None = None,
) -> dict:
    """RRT* on ``occ[H, W]`` (bool, True = obstacle) from ``start`` to ``goal`` ((x, y) cells).

    Runs exactly ``iterations`` iterations (``max_nodes``, if given, caps the tree like the jnp
    planner's buffer: once full, iterations change nothing). Returns a dict with ``success``,
    ``cost`` (inf without a path), ``first_iter`` (-1: never), ``first_cost``, ``cost_curve``
    (best cost after every ``record_every`` iterations), ``path`` ([P, 2], start ... goal),
    ``nodes``, ``n_checks`` (segments checked), ``wall_s`` and ``first_wall_s`` (seconds from
    the start of the loop to the first path, nan: never).
    """
    occ = np.asarray(occ, dtype=bool)
    H, W = occ.shape
    start = np.asarray(start, np.float64).reshape(2)
    goal = np.asarray(goal, np.float64).reshape(2)
    rng = np.random.default_rng(seed)
    cap = iterations + 1 if max_nodes is None else int(max_nodes)

    pos = np.zeros((cap, 2))
    pos[0] = start
    parent = np.zeros(cap, np.int64)
    edge = np.zeros(cap)
    cost = np.zeros(cap)
    goal_dist = np.full(cap, np.inf)
    children: list[list[int]] = [[] for _ in range(cap)]
    n = 1
    n_checks = 0

    best_cost, best_node = math.inf, -1
    first_iter, first_cost, first_wall = -1, math.inf, math.nan
    curve = []
    t0 = time.perf_counter()
    for t in range(iterations):
        # -- sample and extend -------------------------------------------------------------
        if rng.random() < goal_bias:
            x_rand = goal.copy()
        else:
            x_rand = rng.random(2) * np.array([W, H])
        if n < cap:
            d2 = np.sum((pos[:n] - x_rand) ** 2, axis=1)
            i_near = int(np.argmin(d2))
            dist = math.sqrt(d2[i_near])
            x_new = pos[i_near] + (x_rand - pos[i_near]) * min(1.0, step / max(dist, 1e-12))
            ok = dist > 1e-6 and _cell_free(occ, x_new)
            if ok:
                n_checks += 1
                ok = bool(segments_free_np(occ, pos[i_near][None], x_new[None])[0])
        else:
            ok = False
        if ok:
            # -- choose parent in the ball ------------------------------------------------
            r = rewire_radius(n, H, W, step, rewire_factor)
            dn = np.sqrt(np.sum((pos[:n] - x_new) ** 2, axis=1))
            near = np.flatnonzero(dn <= r)
            near = near[near != i_near]
            free = np.zeros(0, bool)
            if near.size:
                n_checks += near.size
                free = segments_free_np(occ, pos[near], np.broadcast_to(x_new, (near.size, 2)))
            p_new, e_new = i_near, float(dn[i_near])
            c_new = cost[i_near] + e_new
            for j, fr in zip(near, free, strict=True):
                if fr and cost[j] + dn[j] < c_new:
                    p_new, e_new, c_new = int(j), float(dn[j]), cost[j] + dn[j]
            k = n
            n += 1
            pos[k], parent[k], edge[k], cost[k] = x_new, p_new, e_new, c_new
            children[p_new].append(k)
            # -- rewire: the near set (and the nearest, if in the ball) -------------------
            cand = list(zip(near.tolist(), free.tolist(), strict=True))
            if p_new != i_near and dn[i_near] <= r:
                cand.append((i_near, True))  # its segment to x_new was checked already
            for j, fr in cand:
                if fr and j != p_new and c_new + dn[j] < cost[j] - REWIRE_EPS:
                    children[parent[j]].remove(j)
                    parent[j], edge[j] = k, float(dn[j])
                    children[k].append(j)
                    stack = [j]  # exact subtree costs, top down
                    while stack:
                        i = stack.pop()
                        cost[i] = cost[parent[i]] + edge[i]
                        stack.extend(children[i])
            # -- connect to the goal ------------------------------------------------------
            g = float(np.hypot(*(goal - x_new)))
            if g <= goal_radius:
                n_checks += 1
                if segments_free_np(occ, x_new[None], goal[None])[0]:
                    goal_dist[k] = g
        via = cost[:n] + goal_dist[:n]
        if np.isfinite(via).any():
            best_node = int(np.argmin(via))
            best_cost = float(via[best_node])
            if first_iter < 0:
                first_iter, first_cost = t + 1, best_cost
                first_wall = time.perf_counter() - t0
        if (t + 1) % record_every == 0:
            curve.append(best_cost)
    wall = time.perf_counter() - t0

    path = np.zeros((0, 2))
    if best_node >= 0:
        chain = [best_node]
        while chain[-1] != 0:
            chain.append(int(parent[chain[-1]]))
        path = np.concatenate([pos[chain[::-1]], goal[None]])
    return dict(
        success=best_node >= 0,
        cost=best_cost,
        first_iter=first_iter,
        first_cost=first_cost,
        cost_curve=np.asarray(curve),
        path=path,
        nodes=n,
        n_checks=n_checks,
        wall_s=wall,
        first_wall_s=first_wall,
    )
