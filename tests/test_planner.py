"""The batched planner against invariants, exact optima and its own contract.

Compilation dominates (each planner program takes seconds to compile, more the more halvings
its buffer has): a test that needs "some planner program" runs ``SMALL`` on the four maps
with ``SMALL_KEYS``-shaped keys, one program for all of them, and a test that varies one
setting varies it from ``SMALL``.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgm_jax import geometry
from rgm_jax.planner import PlannerConfig, plan, plan_batch, rrt

S = 32  # seeds per map for the statistical tests
H = W = 32


def _maps():
    """Four fixed problems whose optimal paths bend in different ways."""
    open_ = np.zeros((H, W), bool)
    wall = np.zeros((H, W), bool)
    wall[0:24, 14:18] = True
    bugtrap = np.zeros((H, W), bool)
    bugtrap[8:24, 8:10] = True  # U opening to the right, start inside, goal to the left
    bugtrap[8:10, 8:22] = True
    bugtrap[22:24, 8:22] = True
    narrow = np.zeros((H, W), bool)
    narrow[15:17, :] = True
    narrow[15:17, 20] = False  # one-cell gap
    occ = np.stack([open_, wall, bugtrap, narrow])
    start = np.array([[2.5, 2.5], [4.5, 4.5], [14.5, 16.5], [4.5, 4.5]])
    goal = np.array([[29.5, 29.5], [28.5, 4.5], [4.5, 29.5], [4.5, 28.5]])
    return occ, start, goal


OCC, START, GOAL = _maps()
OPT = np.array([geometry.optimal_cost(o, s, g)[0]
                for o, s, g in zip(OCC, START, GOAL, strict=True)])
BUDGET = 3000  # the stated budget within which RRT* must come within 5 % of the optimum
CFG = PlannerConfig(algorithm="rrt_star", iterations=BUDGET, max_nodes=3072, step=3.0,
                    record_every=100)
# The shared program: 300 iterations in a buffer of two halvings (512, then 256 slots used)
SMALL = CFG.replace(iterations=300, max_nodes=512)
SMALL_KEYS = (2, len(OCC))  # seeds x problems


def _small_keys(seed):
    return jax.random.split(jax.random.key(seed), SMALL_KEYS)


def _run_small(keys, heur=None, **changes):
    """``SMALL`` (with ``changes``) on the four maps, given their optima."""
    return jax.device_get(plan_batch(OCC, START, GOAL, heur, keys, SMALL.replace(**changes),
                                     opt_cost_B=OPT))


# The statistical tests (32 seeds x 3000 iterations, and HRRT* beside it) are slow: a program
# of their own each, and seconds of planning.
@pytest.fixture(scope="module")
def rrt_star_runs():
    keys = jax.random.split(jax.random.key(0), (S, len(OCC)))
    return jax.device_get(plan_batch(OCC, START, GOAL, None, keys, CFG, opt_cost_B=OPT))


def _tree_edges(res, s, b):
    n = int(res.tree.n[s, b])
    pos = np.stack([res.tree.x[s, b, :n], res.tree.y[s, b, :n]], -1).astype(np.float64)
    par = res.tree.parent[s, b, :n]
    return pos, par, res.tree.cost[s, b, :n], n


def test_optima_are_what_the_maps_say():
    # Independent of the visibility graph: open map is a straight line; the others bend.
    assert OPT[0] == pytest.approx(np.hypot(27, 27), rel=1e-9)
    assert all(np.isfinite(OPT))
    assert all(OPT[1:] > np.linalg.norm(GOAL[1:] - START[1:], axis=1) + 1.0)


@pytest.mark.slow
def test_tree_edges_free_and_costs_exact(rrt_star_runs):
    res = rrt_star_runs
    for s in range(4):
        for b in range(len(OCC)):
            pos, par, cost, n = _tree_edges(res, s, b)
            assert n > 10
            free = geometry.segments_free_np(OCC[b], pos[par[1:]], pos[1:])
            assert free.all(), f"seed {s} map {b}: {np.sum(~free)} tree edges collide"
            want = cost[par] + np.linalg.norm(pos - pos[par], axis=1)
            np.testing.assert_allclose(cost[1:], want[1:], rtol=1e-5, atol=1e-4)
            assert par[0] == 0 and cost[0] == 0


@pytest.mark.slow
def test_paths_free_and_cost_matches(rrt_star_runs):
    res = rrt_star_runs
    for s in range(S):
        for b in range(len(OCC)):
            if not res.success[s, b]:
                continue
            L = int(res.path_len[s, b])
            p = res.path[s, b, :L].astype(np.float64)
            np.testing.assert_allclose(p[0], START[b], atol=1e-5)
            np.testing.assert_allclose(p[-1], GOAL[b], atol=1e-5)
            assert geometry.segments_free_np(OCC[b], p[:-1], p[1:]).all()
            length = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
            assert length == pytest.approx(float(res.cost[s, b]), rel=1e-4)


@pytest.mark.slow
def test_rrt_star_converges_and_never_beats_the_optimum(rrt_star_runs):
    res = rrt_star_runs
    # Every seed solves the first three; the one-cell gap defeats some seeds at this budget
    # (84-94 % solved across the random streams seen), but not the median.
    rate = res.success.mean(axis=0)
    assert (rate[:3] == 1).all() and rate[3] >= 0.75, rate
    ratio = np.where(res.success, res.cost, np.inf) / OPT[None, :]
    assert (ratio >= 1 - 1e-5).all(), f"cost below the exact optimum: {ratio.min()}"
    med = np.median(ratio, axis=0)
    assert (med <= 1.05).all(), f"median cost / optimum after {BUDGET} iterations: {med}"
    # The recorded curve is monotone and ends at the final cost.
    # Monotone up to float32 rounding: the doubling re-sums a moved subtree in a new order.
    curve = np.minimum(res.cost_curve, 1e30)  # inf - inf is nan
    assert (np.diff(curve, axis=-1) <= 1e-5 * curve[..., 1:]).all()
    np.testing.assert_allclose(res.cost_curve[..., -1], res.cost, rtol=1e-6)
    # hit_iter agrees with the curve: once 1.05 * opt is hit, later records are below it.
    hit = res.hit_iter[..., 1]
    target = np.broadcast_to(1.05 * OPT[None], hit.shape)
    assert (res.cost[hit > 0] <= (target * (1 + 1e-6))[hit > 0]).all()
    assert (hit[res.cost < target * (1 - 1e-6)] > 0).all()


def test_same_key_same_result_different_key_different_tree():
    keys = _small_keys(0)
    a, b = _run_small(keys), _run_small(keys)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)
    # A seed's run does not depend on which other seeds share the batch: seed 0's rows are
    # the same beside another seed 1 (in one vmapped chunk, the same program)
    c = _run_small(keys.at[1].set(_small_keys(1)[1]))
    for x, y in zip(jax.tree.leaves(c), jax.tree.leaves(a), strict=True):
        np.testing.assert_array_equal(x[0], y[0])
    assert not np.array_equal(c.tree.x[1], a.tree.x[1])
    assert not np.array_equal(a.tree.x[0], a.tree.x[1])


def test_chunking_does_not_change_results():
    keys = _small_keys(4)
    # the default chunk runs all 8 rows at once
    a, b = _run_small(keys, chunk=1), _run_small(keys)
    np.testing.assert_allclose(a.cost_curve, b.cost_curve, rtol=1e-5)
    np.testing.assert_array_equal(a.first_iter, b.first_iter)
    np.testing.assert_array_equal(a.nodes, b.nodes)


@pytest.mark.parametrize("alg,extra", [
    # A small k_near: near sets truncated, mostly in blocks that did not overflow.
    ("rrt_star", {"k_near": 8}),
    # A heuristic crowds nodes into few buckets; small buckets overflow; k-nearest sets.
    pytest.param("hrrt_star_informed", {"neighbors": "knn", "bucket_cap": 4},
                 marks=pytest.mark.slow),
])
def test_grid_index_gives_the_scans_results_bit_for_bit(alg, extra):
    """The bucket grid changes where queries look, not what they find: the same trees, paths
    and counts as the whole-buffer scan, and the grid's fallbacks ran. Floats may differ in
    the last bit: XLA contracts multiply-adds per program, differently in the two."""
    cfg = PlannerConfig(algorithm=alg, iterations=500, max_nodes=512, step=3.0, chunk=4,
                        index="grid", **extra)
    heur = None
    if cfg.uses_heuristic:
        heur = np.stack([geometry.corridor(o, s, g, 0.1) for o, s, g in zip(OCC, START, GOAL,
                                                                         strict=True)])
    keys = jax.random.split(jax.random.key(7), (2, len(OCC)))
    grid = jax.device_get(plan_batch(OCC, START, GOAL, heur, keys, cfg, opt_cost_B=OPT))
    scan = jax.device_get(plan_batch(OCC, START, GOAL, heur, keys, cfg.replace(index="scan"),
                                     opt_cost_B=OPT))
    def same(a, b):
        if np.issubdtype(np.asarray(a).dtype, np.floating):
            return np.allclose(a, b, rtol=1e-6, atol=0, equal_nan=True)
        return np.array_equal(a, b)

    agree = jax.tree.map(same, grid.replace(n_scans=0), scan.replace(n_scans=0))
    assert all(jax.tree.leaves(agree)), agree
    assert (scan.n_scans == 0).all()
    fell_back = grid.n_scans.sum(axis=(0, 1))
    assert fell_back[0] > 0  # nearest nodes outside the block (early trees)
    if "bucket_cap" in extra:
        assert fell_back[1] > 0  # near sets in overflowing buckets
    else:
        assert fell_back[0] < 0.4 * keys.size * cfg.iterations  # most the grid answered
        # truncated near sets the block answered (its lowest ids) without a scan
        assert fell_back[1] < grid.n_truncated.sum()


def test_relaxation_and_doubling_agree():
    """Two exact subtree updates, written differently, give the same trees."""
    keys = _small_keys(6)
    a, b = _run_small(keys), _run_small(keys, cost_update="relax")
    np.testing.assert_array_equal(a.tree.parent, b.tree.parent)
    np.testing.assert_allclose(a.tree.cost, b.tree.cost, rtol=1e-5, atol=1e-4)


def test_compiles_once_for_new_problems():
    """New problems of the same shapes reuse the compiled planner: ``plan_batch`` itself (its
    host checks, keys and the sharded or single-device program) compiles nothing the second
    time, by JAX's own count of backend compiles."""
    from rgm_jax import timing

    cfg = CFG.replace(iterations=100, max_nodes=128)
    compiled = []
    for shift in (0, 3):
        occ = np.roll(OCC, shift, axis=2)
        start, goal = (START + shift) % W, (GOAL + shift) % W
        keys = jax.random.split(jax.random.key(shift), (2, len(OCC)))
        _, _, comp = timing.timed(plan_batch, occ, start, goal, None, keys, cfg,
                                  opt_cost_B=OPT * (1 + shift))
        compiled.append(comp)
    assert compiled[0] > 0 and compiled[1] == 0, compiled


def test_every_iteration_keeps_the_tree_exact():
    """Step the loop body by hand: after every iteration every cost equals its path sum.
    Unbatched, with the grid index: its fallbacks take their ``lax.cond`` paths here."""
    cfg = PlannerConfig(algorithm="rrt_star", iterations=100, max_nodes=256, step=4.0,
                        index="grid", bucket_cap=8)
    b = 2  # the bug trap rewires a lot
    occ, start, goal = jnp.asarray(OCC[b]), jnp.asarray(START[b], jnp.float32), jnp.asarray(
        GOAL[b], jnp.float32)
    state = rrt.init_state(start, H, W, cfg)
    n_u = rrt.n_uniforms(cfg)
    step = jax.jit(lambda s, t: rrt._iteration(
        s, t, occ, start, goal, jnp.zeros(1), jnp.inf,
        jax.random.uniform(jax.random.fold_in(jax.random.key(3), t), (n_u,)), cfg))
    rewires = leaf_rewires = 0
    for t in range(400):
        prev_parent = np.asarray(state.tree.parent)
        state = step(state, t)
        tr = jax.device_get(state.tree)
        n = int(tr.n)
        rewires += int(np.sum(tr.parent[: n - 1] != prev_parent[: n - 1]))
        pos = np.stack([tr.x[:n], tr.y[:n]], -1)
        want = tr.cost[tr.parent[:n]] + np.linalg.norm(pos - pos[tr.parent[:n]], axis=1)
        np.testing.assert_allclose(tr.cost[1:n], want[1:], rtol=1e-5, atol=1e-4,
                                   err_msg=f"iteration {t}")
        # the child counts that let rewired leaves skip the whole-tree update are exact
        kids = np.bincount(tr.parent[1:n], minlength=cfg.max_nodes)
        np.testing.assert_array_equal(np.asarray(state.n_child), kids, err_msg=f"iteration {t}")
        moved = tr.parent[: n - 1] != prev_parent[: n - 1]
        leaf_rewires += int(np.sum(moved & (kids[: n - 1] == 0)))
    assert rewires > 20  # the check above saw subtrees move
    assert 0 < leaf_rewires < rewires  # and both kinds of update: leaves alone, subtrees


@pytest.mark.slow
def test_hrrt_star_with_corridor_finds_first_path_sooner(rrt_star_runs):
    # The bug trap: uniform sampling rarely finds the way out of the trap's mouth.
    # RRT*: the fixture's runs on it; HRRT*: the same budget and keys
    b = 2
    corr = geometry.corridor(OCC[b], START[b], GOAL[b], 0.1).astype(np.float32)
    keys = jax.random.split(jax.random.key(0), (S, len(OCC)))[:, b:b + 1]
    r_u = jax.tree.map(lambda x: x[:, b:b + 1], rrt_star_runs)
    r_h = plan_batch(OCC[b:b + 1], START[b:b + 1], GOAL[b:b + 1], corr[None], keys,
                     CFG.replace(algorithm="hrrt_star", heuristic_prob=0.6))
    fu = np.where(r_u.success, r_u.first_iter, 10**6)
    fh = np.where(r_h.success, r_h.first_iter, 10**6)
    assert np.median(fh) < np.median(fu), (np.median(fh), np.median(fu))
    assert np.median(r_h.cost) <= np.median(r_u.cost)


def _paths_free(r, occ_B):
    """Every found path of a [seeds, problems] result is collision-free."""
    for s, b in zip(*np.nonzero(r.success), strict=True):
        p = r.path[s, b, :int(r.path_len[s, b])].astype(np.float64)
        assert geometry.segments_free_np(occ_B[b], p[:-1], p[1:]).all(), (s, b)


# RRT: test_refilled_slots_give_the_chunks_results
@pytest.mark.slow
@pytest.mark.parametrize("alg", ["informed_rrt_star", "hrrt_star_informed", "knn"])
def test_other_algorithms_solve_and_stay_valid(alg):
    b = 1
    knn = alg == "knn"
    cfg = PlannerConfig(algorithm="rrt_star" if knn else alg, iterations=1500, max_nodes=2048,
                        step=3.0, neighbors="knn" if knn else "radius")
    heur = geometry.corridor(OCC[b], START[b], GOAL[b], 0.2)[None].astype(np.float32)
    keys = jax.random.split(jax.random.key(2), (8, 1))
    r = jax.device_get(plan_batch(OCC[b:b + 1], START[b:b + 1], GOAL[b:b + 1],
                                  heur if "hrrt" in alg else None, keys, cfg))
    assert r.success.all()
    assert (r.cost >= OPT[b] * (1 - 1e-5)).all()
    _paths_free(r, OCC[b:b + 1])
    assert np.median(r.cost) < 1.10 * OPT[b]


def test_refilled_slots_give_the_chunks_results():
    """Runs that stop at their first path hand their slot to the next run: every row's result
    is what chunks run to their slowest row give (rows of different lengths share slots),
    and a path cut at ``max_path`` points is the uncut path's start. And RRT's results are
    valid: free paths, never below the optimum, done when found, no cost ever rewired."""
    cfg = PlannerConfig(algorithm="rrt", iterations=2000, max_nodes=2001, record_every=50,
                        stop_at_first=True, chunk=4, keep_tree=False)
    keys = jax.random.split(jax.random.key(3), (6, len(OCC)))
    refilled = jax.device_get(plan_batch(OCC, START, GOAL, None, keys,
                                         cfg.replace(max_path=8), opt_cost_B=OPT))
    chunked = jax.device_get(plan_batch(OCC, START, GOAL, None, keys, cfg.replace(refill=False),
                                        opt_cost_B=OPT))
    found = chunked.success
    _paths_free(chunked, OCC)
    assert (chunked.cost[found] >= np.broadcast_to(OPT, found.shape)[found] * (1 - 1e-5)).all()
    np.testing.assert_array_equal(chunked.done_iter[found], chunked.first_iter[found])
    np.testing.assert_array_equal(chunked.cost, chunked.first_cost)
    assert refilled.success.mean() > 0.9 and len(np.unique(refilled.done_iter)) > 12
    same = jax.tree.map(lambda a, b: np.array_equal(a, b, equal_nan=True),
                        refilled.replace(path=0), chunked.replace(path=0))
    assert all(jax.tree.leaves(same)), same
    assert (refilled.path_len[found] > 8).all()  # every path was cut, and reports its length
    np.testing.assert_array_equal(refilled.path, chunked.path[:, :, :8])


def test_unreachable_goal_is_no_error():
    occ = np.zeros((1, 16, 16), bool)
    occ[0, :, 8] = True
    r = plan_batch(occ, [[2.5, 2.5]], [[12.5, 2.5]], config=TINY)
    assert not bool(r.success[0]) and not np.isfinite(r.cost[0]) and int(r.path_len[0]) == 0


TINY = PlannerConfig(iterations=200, max_nodes=256)  # one program for the 16 x 16 map's tests


def _small():
    return np.zeros((1, 16, 16), bool), np.array([[1.5, 1.5]]), np.array([[14.5, 14.5]])


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(occ=np.zeros((16, 16), bool)), "3-D"),
        (dict(occ=np.zeros((1, 16, 16), np.int32)), "bool"),
        (dict(start=np.array([[1.5, 1.5, 0.0]])), r"start_Bx2 must have shape \(1, 2\)"),
        (dict(start=np.array([[16.5, 1.5]])), "outside"),
        (dict(goal=np.array([[np.nan, 1.0]])), "finite"),
        (dict(occ_block=(1, 1)), r"start_Bx2\[0\].*obstacle"),
    ],
)
def test_bad_input_is_named(change, match):
    occ, s, g = _small()
    occ = change.get("occ", occ)
    if "occ_block" in change:
        occ = occ.copy()
        occ[0, 1, 1] = True
    with pytest.raises(ValueError, match=match):
        plan_batch(occ, change.get("start", s), change.get("goal", g))


def test_bad_heuristics():
    occ, s, g = _small()
    cfg = TINY.replace(algorithm="hrrt_star")
    with pytest.raises(ValueError, match="pass heuristic_BxHxW"):
        plan_batch(occ, s, g, None, config=cfg)
    with pytest.raises(ValueError, match=r"shape \(1, h, w\)"):
        plan_batch(occ, s, g, np.ones((16, 16)), config=cfg)
    with pytest.raises(ValueError, match=">= 0"):
        plan_batch(occ, s, g, -np.ones((1, 8, 8)), config=cfg)
    with pytest.warns(UserWarning, match="all zero"):
        # Start and goal swapped: were the empty mask sampled anyway, every sample would land
        # in the last cell, beside the start, and the goal would stay out of reach.
        r = plan_batch(occ, g, s, np.zeros((1, 8, 8)), config=cfg.replace(goal_bias=0.0))
    assert bool(r.success[0])  # it planned, sampling uniformly, on the open map


def test_bad_config_is_named():
    with pytest.raises(ValueError, match="PlannerConfig.algorithm"):
        PlannerConfig(algorithm="prm")
    with pytest.raises(ValueError, match="multiple of record_every"):
        PlannerConfig(iterations=150, record_every=100)
    with pytest.raises(ValueError, match="heuristic_prob"):
        PlannerConfig(heuristic_prob=1.5)
    for bad in (-1, 2.0, True, "100"):
        with pytest.raises(ValueError, match=r"PlannerConfig.fallback_after=.*None or an int"):
            PlannerConfig(fallback_after=bad)
    assert PlannerConfig(fallback_after=0).fallback_after == 0


def test_heuristic_sampling_follows_the_mask():
    from rgm_jax.planner import sampling

    mask = np.zeros((8, 8), np.float32)
    mask[2, 5] = 3.0
    mask[6, 1] = 1.0
    cdf = sampling.heuristic_cdf(jnp.asarray(mask))
    u = jax.random.uniform(jax.random.key(0), (4000, 3))
    pts = np.asarray(jax.vmap(lambda v: sampling.from_cdf(v, cdf, 8, 8))(u))
    cells = np.floor(pts).astype(int)
    in_a = (cells[:, 0] == 5) & (cells[:, 1] == 2)
    in_b = (cells[:, 0] == 1) & (cells[:, 1] == 6)
    assert (in_a | in_b).all()
    assert in_a.mean() == pytest.approx(0.75, abs=0.03)


def test_heuristic_modes_weigh_cells_as_documented():
    """proportional: h; free: h off the obstacles; threshold: uniform over free cells with
    h > t. Sampled cell frequencies follow the weights."""
    from rgm_jax.planner import sampling

    h = jnp.asarray(np.array([[0.9, 0.1], [0.6, 0.3]], np.float32))
    occ = jnp.asarray(np.array([[False, False], [True, False]]))
    want = {"proportional": [0.9, 0.1, 0.6, 0.3], "free": [0.9, 0.1, 0.0, 0.3],
            "threshold": [1.0, 0.0, 0.0, 0.0]}
    u = jax.random.uniform(jax.random.key(1), (6000, 3))
    for mode, w in want.items():
        wts = sampling.heuristic_weights(h, occ, mode, 0.5)
        np.testing.assert_allclose(np.asarray(wts).ravel(), w, err_msg=mode)
        cdf = sampling.heuristic_cdf(wts)
        pts = np.asarray(jax.vmap(lambda v, cdf=cdf: sampling.from_cdf(v, cdf, 2, 2))(u))
        cell = np.floor(pts[:, 1]).astype(int) * 2 + np.floor(pts[:, 0]).astype(int)
        freq = np.bincount(cell, minlength=4) / len(cell)
        np.testing.assert_allclose(freq, np.array(w) / sum(w), atol=0.02, err_msg=mode)
    with pytest.raises(ValueError, match="heuristic_mode"):
        PlannerConfig(heuristic_mode="softmax")
    # nothing above the threshold: the heuristic has no mass, the planner samples uniformly
    assert float(sampling.heuristic_cdf(sampling.heuristic_weights(h, occ, "threshold",
                                                                   0.95))[-1]) == 0.0


def test_informed_samples_stay_in_the_ellipse():
    from rgm_jax.planner import sampling

    s, g = jnp.array([4.0, 4.0]), jnp.array([12.0, 4.0])
    u = jax.random.uniform(jax.random.key(0), (2000, 16))
    pts = jax.vmap(lambda v: sampling.informed(v[:2], v, s, g, jnp.float32(10.0), 16, 16))(u)
    pts = np.asarray(pts)
    sums = np.linalg.norm(pts - np.asarray(s), axis=1) + np.linalg.norm(pts - np.asarray(g),
                                                                        axis=1)
    assert (sums <= 10.0 + 1e-4).all()
    assert sums.max() > 9.5  # fills the ellipse out to its boundary, not just the focal line


def test_single_problem_api_matches_batch():
    occ, s, g = _small()
    cfg = TINY
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        one = plan(occ[0], s[0], g[0], key=jax.random.key(5), config=cfg)
    batch = plan_batch(occ, s, g, None, jax.random.key(5)[None], cfg)
    np.testing.assert_array_equal(one.cost, batch.cost[0])


@pytest.mark.slow
def test_common_random_numbers_pair_the_algorithms():
    """Same key, same uniform samples: HRRT* that never samples its heuristic is RRT* bit for
    bit, and Informed RRT* grows RRT*'s tree until its first path."""
    heur = np.stack([geometry.corridor(o, s, g, 0.2) for o, s, g in zip(OCC, START, GOAL,
                                                                         strict=True)])
    keys = _small_keys(4)
    rrt_ = _run_small(keys)
    never_h = _run_small(keys, heur.astype(np.float32), algorithm="hrrt_star",
                         heuristic_prob=0.0)
    for f in ("cost", "first_iter", "first_cost", "nodes", "cost_curve"):
        np.testing.assert_array_equal(getattr(never_h, f), getattr(rrt_, f), err_msg=f)
    for f in ("x", "y", "parent", "cost"):
        np.testing.assert_array_equal(getattr(never_h.tree, f), getattr(rrt_.tree, f), err_msg=f)
    informed = _run_small(keys, algorithm="informed_rrt_star")
    assert (rrt_.first_iter >= 0).sum() >= 4  # runs with a path, where informed sampling starts
    np.testing.assert_array_equal(informed.first_iter, rrt_.first_iter)
    np.testing.assert_array_equal(informed.first_cost, rrt_.first_cost)
    assert not np.array_equal(informed.cost_curve, rrt_.cost_curve)  # then they part


# HRRT* that samples nothing but its heuristic (the goal aside): every difference the fallback
# makes shows at once. SMALL's buffers and budget, on problems of SMALL's shapes.
HRRT_ONLY_H = SMALL.replace(algorithm="hrrt_star", heuristic_prob=1.0)
FALLBACK = 100  # the dead-end tests' fallback_after: a record boundary, a third of the budget


def _dead_ends():
    """Problems 0, 1: the heuristic's mass lies only in a walled-off pocket (bottom left) and
    a wall hangs between start and goal, so goal-biased steering stops at it too: the tree
    grows to the walls and stays there. Problems 2, 3: open maps, the near-optimal corridor."""
    occ = np.zeros((4, H, W), bool)
    occ[:2, 0:12, 14:18] = True
    occ[:2, 20:32, 0:12] = True
    occ[:2, 22:30, 2:10] = False
    start = np.array([[4.5, 4.5], [6.5, 8.5], [4.5, 16.5], [16.5, 4.5]])
    goal = np.array([[28.5, 4.5], [28.5, 8.5], [26.5, 16.5], [16.5, 26.5]])
    heur = np.zeros((4, H, W), np.float32)
    heur[:2, 22:30, 2:10] = 1.0
    heur[2:] = [geometry.corridor(occ[b], start[b], goal[b], 0.1) for b in (2, 3)]
    opt = np.array([geometry.optimal_cost(o, s, g)[0] for o, s, g in zip(occ, start, goal,
                                                                         strict=True)])
    return occ, start, goal, heur, opt


@pytest.fixture(scope="module")
def dead_ends():
    """``run(**changes)``: ``HRRT_ONLY_H`` with ``changes`` on ``_dead_ends`` (``heur=None``
    for the algorithms without one), and plain HRRT*'s runs there."""
    occ, start, goal, heur, opt = _dead_ends()
    keys = _small_keys(11)

    def run(heur=heur, **changes):
        return jax.device_get(plan_batch(occ, start, goal, heur, keys,
                                         HRRT_ONLY_H.replace(**changes), opt_cost_B=opt))

    return run, run()


def _assert_same_runs(a, b, rows=slice(None)):
    """Every field of two results (of the problems ``rows``), bit for bit."""
    for (path, x), y in zip(jax.tree_util.tree_flatten_with_path(a)[0], jax.tree.leaves(b),
                            strict=True):
        np.testing.assert_array_equal(np.asarray(x)[:, rows], np.asarray(y)[:, rows],
                                      err_msg=jax.tree_util.keystr(path))


@pytest.mark.parametrize("alg, base", [
    ("hrrt_star", "rrt_star"),
    pytest.param("hrrt_star_informed", "informed_rrt_star", marks=pytest.mark.slow),
])
def test_fallback_after_zero_is_the_base_planner_bit_for_bit(dead_ends, alg, base):
    """``fallback_after=0``: no run has a path before its first iteration here, so no run
    samples its heuristic, and the uniforms it draws are the base planner's (STREAMS)."""
    run, plain = dead_ends
    never = run(algorithm=alg, fallback_after=0)
    _assert_same_runs(never, run(heur=None, algorithm=base))
    assert never.success[:, :2].any() and not plain.success[:, :2].any()  # the rule acted


def test_fallback_after_the_budget_is_plain_hrrt_star(dead_ends):
    run, plain = dead_ends
    _assert_same_runs(run(fallback_after=HRRT_ONLY_H.iterations), plain)


def test_fallback_leaves_a_heuristic_that_led_nowhere(dead_ends):
    """A heuristic that has found no path by iteration ``fallback_after`` is dropped: the same
    tree until then, then the base sampler's, which finds the way the heuristic hid. A run
    whose heuristic found its path before then keeps it, bit for bit."""
    run, plain = dead_ends
    fell = run(fallback_after=FALLBACK)
    dead, good = slice(0, 2), slice(2, 4)
    # Plain HRRT*: the tree reaches the walls in a few nodes and never grows again.
    n_SxB = plain.nodes[:, dead]
    assert not plain.success[:, dead].any() and (n_SxB < 20).all()
    for s, b in np.ndindex(n_SxB.shape):
        for f in ("x", "y"):  # the nodes of the first FALLBACK iterations, in their slots
            np.testing.assert_array_equal(getattr(fell.tree, f)[s, b, :n_SxB[s, b]],
                                          getattr(plain.tree, f)[s, b, :n_SxB[s, b]])
    r = FALLBACK // HRRT_ONLY_H.record_every
    np.testing.assert_array_equal(fell.cost_curve[:, dead, :r], plain.cost_curve[:, dead, :r])
    assert fell.success[:, dead].all() and (fell.first_iter[:, dead] > FALLBACK).all()
    assert (fell.nodes[:, dead] > n_SxB).all()
    # The corridors led to a path early: those runs never fall back.
    assert ((plain.first_iter[:, good] > 0) & (plain.first_iter[:, good] <= FALLBACK)).all()
    _assert_same_runs(fell, plain, good)


def test_a_path_in_the_last_trusted_iteration_keeps_the_heuristic(dead_ends):
    """The boundary end to end: a run whose first path came in iteration k - 1 (``first_iter``
    k, iterations done) has a path by iteration k and keeps the heuristic, bit for bit; the
    runs without a path by then fall back."""
    run, plain = dead_ends
    first_SxB = np.where(plain.success, plain.first_iter, 10**6)
    s, b = np.unravel_index(np.argmin(first_SxB), first_SxB.shape)
    k = int(first_SxB[s, b])
    assert 0 < k < FALLBACK
    fell = run(fallback_after=k)
    _assert_same_runs(jax.tree.map(lambda x: x[s:s + 1], fell),
                      jax.tree.map(lambda x: x[s:s + 1], plain), slice(b, b + 1))
    later = first_SxB > k  # the corridors' later paths too
    assert later.any() and not np.array_equal(fell.tree.x[later], plain.tree.x[later])


def test_fallback_rule_at_its_boundaries():
    """With ``fallback_after = k``: the heuristic before iteration k; from k on only in a run
    whose first path came within iterations 0..k-1. ``first_iter`` counts the iterations
    done, so a path found in iteration k - 1 is ``first_iter == k`` (0: the start reached the
    goal)."""
    from rgm_jax.planner import sampling

    k = 5

    def trusts(t, first):
        return bool(rrt.trusts_heuristic(jnp.int32(t), jnp.int32(first), k))

    assert trusts(0, -1) and trusts(k - 1, -1) and not trusts(k, -1) and not trusts(k + 9, -1)
    assert trusts(k, k) and trusts(k + 9, k) and trusts(k, 0) and trusts(k + 9, 1)
    assert not trusts(k, k + 1) and not trusts(k + 9, k + 1)
    # What _sample draws at iteration t: the heuristic's cell, else the uniform point, both
    # from the same uniforms (no goal samples, no heuristic coin).
    occ, s, g = _small()
    mask = np.zeros((16, 16), np.float32)
    mask[12, 3] = 1.0
    cdf = sampling.heuristic_cdf(jnp.asarray(mask))
    cfg = TINY.replace(algorithm="hrrt_star", heuristic_prob=1.0, goal_bias=0.0,
                       fallback_after=k)
    u = jax.random.uniform(jax.random.key(0), (rrt.n_uniforms(cfg),))
    x_h = np.asarray(sampling.from_cdf(u[4:7], cdf, 16, 16))
    x_u = np.asarray(sampling.uniform(u[2:4], 16, 16))
    assert not np.array_equal(x_h, x_u)
    state = rrt.init_state(jnp.asarray(s[0], jnp.float32), 16, 16, cfg)
    for t, first in [(0, -1), (k - 1, -1), (k, -1), (k + 9, -1), (k, k), (k + 9, k), (k, 0),
                     (k, k + 1), (k + 9, k + 1)]:
        x = rrt._sample(u, jnp.int32(t), state.replace(first_iter=jnp.int32(first)),
                        jnp.asarray(s[0]), jnp.asarray(g[0]), cdf, 16, 16, cfg)
        np.testing.assert_array_equal(x, x_h if trusts(t, first) else x_u, err_msg=(t, first))


def test_buffer_prefixes_for_any_buffer_size():
    """The used-prefix work (cost update, fallback scans) halves any buffer, odd ones too
    (callers size buffers iterations + 1): a 6001-slot buffer early in a run works on 256."""
    from rgm_jax.planner import tree as tree_mod

    assert tree_mod._prefixes(6001) == (6001, 4096, 2048, 1024, 512, 256)
    assert tree_mod._prefixes(2048) == (2048, 1024, 512, 256)
    assert tree_mod._prefixes(2049) == (2049, 2048, 1024, 512, 256)
    assert tree_mod._prefixes(200) == (200,)
    size = jax.jit(lambda n: tree_mod.on_used(n, 6001, lambda S: jnp.int32(S)))
    assert [int(size(n)) for n in (1, 256, 257, 4096, 4097, 6001)] == [256, 256, 512, 4096,
                                                                          6001, 6001]

    def width(parent, edge, run, root):  # the prefix the flat doubling was handed, per slot
        return jnp.full(parent.shape, parent.shape[0], jnp.float32)

    B = 2
    got = tree_mod._on_prefix(width, jnp.zeros((B, 6001), jnp.int32), jnp.zeros((B, 6001)),
                              jnp.array([True, False]), jnp.array([300, 5000]))
    assert float(got[0, 0]) == B * 512  # the running row's 300 nodes; the idle row's ignored
    assert float(got[0, 600]) == 0


@pytest.mark.slow
def test_results_do_not_depend_on_the_buffer_while_the_tree_fits():
    # 512 slots (halved to 256), 513 (to 512, 256) and 1500 (to 1024, 512, 256)
    keys = _small_keys(6)
    res = [_run_small(keys, max_nodes=N) for N in (512, 513, 1500)]
    for r in res[1:]:
        for f in ("cost", "first_iter", "first_cost", "cost_curve", "hit_iter", "nodes",
                  "n_checks", "n_truncated", "n_scans", "path_len"):
            np.testing.assert_array_equal(getattr(r, f), getattr(res[0], f), err_msg=f)
        n = int(res[0].nodes.max())
        assert 256 < n < 512  # past the first halving, within every buffer
        for f in ("x", "y", "parent", "cost", "goal_dist"):
            np.testing.assert_array_equal(getattr(r.tree, f)[..., :n],
                                          getattr(res[0].tree, f)[..., :n], err_msg=f)


@pytest.mark.parametrize("alg,ratio", [
    ("rrt", 1.4), ("rrt_star", 1.05),  # the fast tier's; the heuristic and informed ones slow
    *(pytest.param(a, 1.05, marks=pytest.mark.slow)
      for a in ("hrrt_star", "informed_rrt_star", "hrrt_star_informed"))])
def test_stop_at_target_keeps_the_full_runs_hits(alg, ratio):
    """A run stopped within ``ratio`` of its optimum (its slot refilled) reports the full
    run's first-path and target iterations bit for bit, and marks what it did not run to see.
    The full run is the same program given no optimum (so it never stops), its best cost
    recorded every iteration: its hits, read off that curve with the planner's float32
    product, are exact. (RRT never rewires, so within 5 % is rare for it: a looser target.)"""
    T = 1500 if alg == "rrt" else 800  # budgets within which some runs stop and some don't
    cfg = PlannerConfig(algorithm=alg, iterations=T, max_nodes=T + 1, step=3.0, chunk=4,
                        keep_tree=False, max_path=2, target_ratios=(1.01, ratio, 2.0),
                        record_every=1, stop_at_target=ratio)
    heur = np.stack([geometry.corridor(o, s, g, 0.2) for o, s, g in zip(OCC, START, GOAL,
                                                                         strict=True)])
    h = heur.astype(np.float32) if cfg.uses_heuristic else None
    keys = jax.random.split(jax.random.key(8), (4, len(OCC)))
    full = jax.device_get(plan_batch(OCC, START, GOAL, h, keys, cfg))  # no optimum: no stop
    stop = jax.device_get(plan_batch(OCC, START, GOAL, h, keys, cfg, opt_cost_B=OPT))
    assert (full.done_iter == T).all() and (full.hit_iter == -1).all()
    curve = full.cost_curve  # [S, B, T]: best cost after iterations 1..T

    def first(ok):  # first iteration (1-based) where ok, -1 if never
        return np.where(ok.any(-1), ok.argmax(-1) + 1, -1)

    opt32 = np.broadcast_to(OPT.astype(np.float32), curve.shape[:2])[..., None]
    want = np.stack([first(curve <= np.float32(r) * opt32) for r in cfg.target_ratios], -1)
    np.testing.assert_array_equal(stop.first_iter, first(np.isfinite(curve)))
    np.testing.assert_array_equal(stop.success, np.isfinite(curve[..., -1]))
    np.testing.assert_array_equal(stop.first_cost, np.take_along_axis(
        curve, np.maximum(stop.first_iter - 1, 0)[..., None], -1)[..., 0])
    hit = want[..., 1]
    np.testing.assert_array_equal(stop.hit_iter[..., 1:], want[..., 1:])
    early = hit > 0
    assert 4 <= early.sum() < early.size - 1, "the test needs runs that stop and runs that don't"
    np.testing.assert_array_equal(stop.done_iter, np.where(early, hit, T))
    # within 1 %: known where reached by the stop, else UNKNOWN (never a silent -1)
    tight = want[..., 0]
    same = ~early | (tight == hit)
    np.testing.assert_array_equal(stop.hit_iter[..., 0][same], tight[same])
    assert (stop.hit_iter[..., 0][~same] == rrt.UNKNOWN).all() and (~same).any()
    # the records up to the stop are the full runs'; the later ones are nan
    made = np.arange(1, T + 1) <= stop.done_iter[..., None]
    np.testing.assert_array_equal(stop.cost_curve[made], curve[made])
    assert np.isnan(stop.cost_curve[~made]).all() and (~made).any()
    np.testing.assert_array_equal(stop.cost[~early], full.cost[~early])
    assert (stop.cost[early] <= (np.float32(ratio) * opt32[..., 0])[early]).all()


def test_a_start_that_reaches_the_goal_is_a_path_at_iteration_zero():
    """Start within goal_radius of the goal, the segment free (start == goal too): solved
    before the first iteration, by the root itself (the shared program)."""
    d = np.array([0.0, 0.5, 1.2, 1.0])[:, None] * np.array([[0.6, 0.8]])
    goal = START + d
    r = jax.device_get(plan_batch(OCC, START, goal, None, _small_keys(9), SMALL))
    assert r.success.all() and (r.first_iter == 0).all()
    cost = np.broadcast_to(np.linalg.norm(d, axis=1), r.cost.shape)
    np.testing.assert_allclose(r.cost, cost, atol=1e-6)
    np.testing.assert_allclose(r.first_cost, r.cost, rtol=1e-6)  # later nodes: rounding only
    assert (r.path_len[:, :3] == 2).all()  # the last one's tree found an equal path by rounding
    np.testing.assert_allclose(r.path[:, :, 0], np.broadcast_to(START, (2, 4, 2)), atol=1e-6)
    end = np.take_along_axis(r.path, (r.path_len - 1)[..., None, None], 2)[:, :, 0]
    np.testing.assert_allclose(end, np.broadcast_to(goal, end.shape), atol=1e-6)
