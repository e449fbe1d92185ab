"""One planning problem, start to finish, as a pure function: RRT, RRT*, HRRT*, Informed RRT*.

``_iteration`` is one iteration as a short sequence of named phases; the tree's queries are in
``query.py``, the phases RRT* adds (near set, choose-parent, rewire, subtree costs) in
``star.py``.

``plan_one`` runs a static number of iterations in record chunks (``record``, a ``fori_loop``
of iterations), so ``vmap`` over problems and seeds is free; a problem that is ``done``
(``stop_at_first``, ``stop_at_target``) or whose buffer is full simply stops changing. When
runs can stop early the chunks run in a while loop that ends once every run vmapped together
is done; ``batch.py``
drives ``start_run`` / ``record`` / ``finish`` itself to refill the slots of runs that are
over. ``plan_batch`` in ``batch.py`` is the checked entry point.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from rgm_jax.geometry import point_free, segment_free
from rgm_jax.planner import index, query, sampling, star
from rgm_jax.planner.config import PlannerConfig
from rgm_jax.planner.tree import INF, Tree, empty_tree, extract_path

# hit_iter of a run that stopped early (stop_at_first, stop_at_target) before it came within
# that target: whether it would have within the budget is not known (-1 says it never did).
UNKNOWN = -2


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


def _iteration(state: _State, t, occ, start, goal, cdf, opt_cost, u, cfg: PlannerConfig):
    """Iteration ``t`` (0-based) with its uniforms ``u`` ``[n_uniforms(cfg)]``: sample, steer
    from the nearest node, keep the new node if it and its edge are free (RRT*: choose its
    parent in its near set, then rewire the set through it), connect it to the goal, and
    update the best path and the milestones. A run that is done or full only stops changing."""
    H, W = occ.shape
    tree = state.tree
    active = (state.done_iter < 0) & (tree.n < cfg.max_nodes)

    x_rand = _sample(u, t, state, start, goal, cdf, H, W, cfg)
    i_near, d2_near, scan_nearest = query.nearest(tree, state.grid, x_rand, active, H, W, cfg)
    i_near, x_near, x_new, dist = _steer(tree, i_near, d2_near, x_rand, cfg)
    tried, ok = _collision(occ, x_near, x_new, dist, active, cfg)
    n_checks = state.n_checks + tried.astype(jnp.int32)
    e_near = jnp.linalg.norm(x_new - x_near)

    parent_new, edge_new = i_near, e_near  # without rewiring the nearest is the parent
    parent, edge, n_child = tree.parent, tree.edge, state.n_child
    n_truncated, scan_near = state.n_truncated, jnp.array(False)
    if cfg.rewires:
        near, n_checks, n_truncated, scan_near = star.near_set(
            tree, state.grid, n_child, occ, x_new, ok, n_checks, n_truncated, cfg)
        parent_new, edge_new, c_new = star.choose_parent(tree, near, i_near, e_near, cfg)
        rewired, ok, parent, edge = star.rewire(tree, near, c_new, ok, cfg)
    slot, n_used, tree_new = _insert(tree, parent, edge, ok, x_new, parent_new, edge_new, cfg)
    if cfg.rewires:
        n_child = star.count_children(n_child, rewired, near, ok, parent_new, slot, cfg)
        tree_new = star.rewired_costs(tree_new, rewired, near, c_new, n_used, cfg)

    g_dist, near_goal, goal_free = _goal_connect(occ, goal, x_new, ok, cfg)
    n_checks += near_goal.astype(jnp.int32)
    state = _register(state, tree_new, slot, ok, x_new, g_dist, goal_free, H, W, cfg)
    best_node, best_cost, scan_goal = _best(state, slot, g_dist, goal_free, cfg)
    first_iter, first_cost, hit_iter, done_iter = _milestones(state, t, best_cost, opt_cost, cfg)
    return state.replace(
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


def _steer(tree: Tree, i_near, d2_near, x_rand, cfg: PlannerConfig):
    """The nearest node (clamped: an inactive run's grid answer may be empty), its position,
    and the new point at most ``step`` from it towards ``x_rand``, with their distance."""
    i_near = jnp.minimum(i_near, cfg.max_nodes - 1)
    x_near = jnp.stack([tree.x[i_near], tree.y[i_near]])
    dist = jnp.sqrt(d2_near)
    x_new = x_near + (x_rand - x_near) * jnp.minimum(1.0, cfg.step / jnp.maximum(dist, 1e-12))
    return i_near, x_near, x_new, dist


def _collision(occ, x_near, x_new, dist, active, cfg: PlannerConfig):
    """Whether the new point was tried (a run still active, a real step, a free cell: one
    segment check) and kept (its segment from the nearest node is free too)."""
    tried = active & (dist > 1e-6) & point_free(occ, x_new)
    return tried, tried & segment_free(occ, x_near, x_new, cfg.max_segment)


def _insert(tree: Tree, parent, edge, ok, x_new, parent_new, edge_new, cfg: PlannerConfig):
    """The new node written to slot ``tree.n`` where ``ok`` (else ``slot`` is N: nothing is):
    its slot, the slots used with it, and the tree with its buffers (``n`` and ``goal_dist``
    as they were: ``_register`` counts it in)."""
    slot = jnp.where(ok, tree.n, cfg.max_nodes)
    n_used = tree.n + ok.astype(jnp.int32)
    parent = parent.at[slot].set(parent_new, mode="drop")
    edge = edge.at[slot].set(edge_new, mode="drop")
    px = tree.x.at[slot].set(x_new[0], mode="drop")
    py = tree.y.at[slot].set(x_new[1], mode="drop")
    cost = tree.cost.at[slot].set(tree.cost[parent_new] + edge_new, mode="drop")
    return slot, n_used, tree.replace(x=px, y=py, parent=parent, edge=edge, cost=cost)


def _goal_connect(occ, goal, x_new, ok, cfg: PlannerConfig):
    """The new node's distance to the goal, whether it is within ``goal_radius`` (one segment
    check) and whether it connects there (that segment is free)."""
    g_dist = jnp.linalg.norm(goal - x_new)
    near_goal = ok & (g_dist <= cfg.goal_radius)
    return g_dist, near_goal, near_goal & segment_free(occ, x_new, goal, cfg.max_segment)


def _register(state: _State, tree_new: Tree, slot, ok, x_new, g_dist, goal_free, H, W,
              cfg: PlannerConfig) -> _State:
    """The state with the new node counted in: its goal distance, the tree's ``n``, its bucket
    in the grid, and the list of goal nodes."""
    n_old = state.tree.n
    goal_dist = tree_new.goal_dist.at[slot].set(jnp.where(goal_free, g_dist, INF), mode="drop")
    tree = tree_new.replace(goal_dist=goal_dist, n=n_old + ok.astype(jnp.int32))
    grid = state.grid
    if cfg.index == "grid":
        grid = index.insert(grid, ok, n_old, x_new, H, W, cfg)
    Q = state.goal_ids.shape[0]
    goal_ids = state.goal_ids.at[jnp.where(goal_free & (state.n_goal < Q), state.n_goal, Q)].set(
        n_old, mode="drop")
    n_goal = state.n_goal + goal_free.astype(jnp.int32)
    return state.replace(tree=tree, grid=grid, goal_ids=goal_ids, n_goal=n_goal)


def _best(state: _State, slot, g_dist, goal_free, cfg: PlannerConfig):
    """The best goal node and its path's cost after the insertion (``state`` has the node),
    and whether the list of goal nodes could not tell."""
    if cfg.rewires:
        return query.best_goal(state.tree, state.goal_ids, state.n_goal, cfg)
    # Costs never change without rewiring: only the new node can improve the best.
    tree = state.tree
    c_goal = jnp.where(goal_free, tree.cost[jnp.minimum(slot, cfg.max_nodes - 1)] + g_dist, INF)
    better = c_goal < state.best_cost
    best_cost = jnp.where(better, c_goal, state.best_cost)
    best_node = jnp.where(better, slot, state.best_node)
    return best_node, best_cost, jnp.array(False)


def _milestones(state: _State, t, best_cost, opt_cost, cfg: PlannerConfig):
    """``first_iter``, ``first_cost``, ``hit_iter`` and ``done_iter`` after iteration ``t``
    with this best cost: each set once, at the iteration it first holds."""
    found = jnp.isfinite(best_cost)
    it = t + 1  # iterations done
    first_now = found & (state.first_iter < 0)
    first_iter = jnp.where(first_now, it, state.first_iter)
    first_cost = jnp.where(first_now, best_cost, state.first_cost)
    hit_iter = jnp.where(_within(best_cost, opt_cost, cfg.target_ratios) & (state.hit_iter < 0),
                         it, state.hit_iter)
    done_iter = jnp.where((state.done_iter < 0) & _stops(best_cost, opt_cost, cfg), it,
                          state.done_iter)
    return first_iter, first_cost, hit_iter, done_iter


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
