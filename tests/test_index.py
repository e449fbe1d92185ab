"""The planner's bucket grid against brute force, and the batching rules that keep it cheap.

Queries run under ``vmap`` (as in the planner, where the fallback's own batching rule runs)
and one at a time (``lax.cond``), on trees spread over the map, crowded into a few buckets
(buckets overflow) and early and sparse (empty neighbourhoods).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgm_jax.planner import PlannerConfig, index, query, rrt
from rgm_jax.planner.rowwise import rowwise
from rgm_jax.planner.tree import path_costs

H = W = 32
N = 256
CFG = PlannerConfig(step=3.0, max_nodes=N, k_near=12, index="grid", bucket_cap=8)
Q = 64  # queries per tree


def _points(kind: str, seed: int) -> tuple[np.ndarray, int]:
    rng = np.random.default_rng(seed)
    if kind == "spread":
        n = 200
        p = rng.uniform(0, [W, H], (n, 2))
    elif kind == "crowded":  # a heuristic's corridor: most nodes in a few buckets
        n = 240
        p = np.clip(rng.normal([12.0, 20.0], 1.2, (n, 2)), 0, W - 1e-3)
        p[: n // 6] = rng.uniform(0, [W, H], (n // 6, 2))
    else:  # sparse: an early tree
        n = 6
        p = rng.uniform(0, [W, H], (n, 2))
    out = np.zeros((N, 2), np.float32)
    out[:n] = p
    return out, n


def _queries(seed: int, P_Nx2: np.ndarray, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed + 100)
    q = rng.uniform(0, [W, H], (Q, 2))
    # Half the queries sit on or beside nodes, where near sets are full and ties likely.
    q[: Q // 2] = P_Nx2[rng.integers(0, n, Q // 2)] + rng.normal(0, 0.5, (Q // 2, 2))
    q[:4] = P_Nx2[:4]  # exactly on a node: distance 0
    return np.clip(q, 0, W - 1e-3).astype(np.float32)


@jax.jit
def _state(P_Nx2, n):
    """A planner state holding nodes P[:n] (tree and grid), as the iterations would build it."""
    s = rrt.init_state(P_Nx2[0], H, W, CFG)

    def add(g, i):
        return index.insert(g, (i > 0) & (i < n), i, P_Nx2[i], H, W, CFG), None

    grid, _ = jax.lax.scan(add, s.grid, jnp.arange(N))
    tree = s.tree.replace(x=P_Nx2[:, 0], y=P_Nx2[:, 1], n=n)
    return s.replace(tree=tree, grid=grid)


@jax.jit
def _answers(state, q_Qx2, r2):
    def one(s, p):
        i, d2, scan_i = query.nearest(s.tree, s.grid, p, jnp.array(True), H, W, CFG)
        nb, count, scan_nb = query.near(s.tree, s.grid, p, r2, jnp.array(True), H, W, CFG)
        return i, d2, nb, count, scan_i, scan_nb

    # Trees and queries batched together, as in the planner: the fallbacks' batching rule.
    states = jax.tree.map(lambda x: jnp.broadcast_to(x, (Q,) + x.shape), state)
    return jax.vmap(one)(states, q_Qx2)


@jax.jit
def _answer_one(state, p_2, r2):
    i, d2, _ = query.nearest(state.tree, state.grid, p_2, jnp.array(True), H, W, CFG)
    nb, count, _ = query.near(state.tree, state.grid, p_2, r2, jnp.array(True), H, W, CFG)
    return i, d2, nb, count


def _brute(P_Nx2, n, p, r2, K):
    d2 = ((P_Nx2[:n, 0] - p[0]) ** 2 + (P_Nx2[:n, 1] - p[1]) ** 2).astype(np.float32)
    i = int(np.flatnonzero(d2 == d2.min())[0])  # the lowest index on ties
    ball = np.flatnonzero(d2 <= r2)
    return i, d2[i], set(ball[:K].tolist()), len(ball)


@pytest.mark.parametrize("kind,seed", [("spread", 0), ("crowded", 1), ("sparse", 2)])
def test_queries_equal_brute_force(kind, seed):
    P, n = _points(kind, seed)
    q = _queries(seed, P, n)
    state = _state(jnp.asarray(P), jnp.int32(n))
    if kind == "crowded":
        assert int(jnp.max(state.grid.count)) > CFG.bucket_cap * 3  # buckets did overflow
    r2 = jnp.float32(2.5**2)
    i, d2, nb, count, scan_i, scan_nb = jax.device_get(_answers(state, jnp.asarray(q), r2))
    # Both ways of answering are exercised: from the block, and by the fallback scan.
    if kind == "sparse":
        assert Q // 4 < scan_i.sum() < Q
    if kind == "crowded":
        assert 0 < scan_nb.sum() < Q and 0 < scan_i.sum() < Q
    K = CFG.k_near
    for k in range(Q):
        bi, bd2, bset, bcount = _brute(P, n, q[k], 2.5**2, K)
        # XLA may fuse the squares into a multiply-add: distances agree to rounding.
        assert i[k] == bi and d2[k] == pytest.approx(bd2, rel=1e-5, abs=1e-6), (
            f"nearest of query {k} ({kind})")
        assert set(nb[k][nb[k] < N].tolist()) == bset, f"near set of query {k} ({kind})"
        assert count[k] == bcount, f"ball count of query {k} ({kind})"
    # Unbatched, the fallbacks run through lax.cond: same answers.
    for k in (0, 5, Q - 1):
        one = jax.device_get(_answer_one(state, jnp.asarray(q[k]), r2))
        assert int(one[0]) == i[k] and set(one[2][one[2] < N].tolist()) == set(
            nb[k][nb[k] < N].tolist())


def test_rowwise_runs_the_slow_path_for_needing_rows_only():
    calls = []

    def slow(fast, x):
        calls.append(x.shape)  # traced once per compiled path
        return fast * 0 + x**2

    f = rowwise(slow)
    x = jnp.arange(6.0)
    need = jnp.array([True, False, False, True, False, True])
    out = jax.jit(jax.vmap(f))(need, -x, x)
    np.testing.assert_array_equal(out, np.where(need, x**2, -x))
    assert calls[-1] == ()  # the batched rule calls slow on one row at a time
    # Nested vmaps (seeds x problems) and a scalar fast answer broadcast to every row.
    out2 = jax.vmap(jax.vmap(f, in_axes=(0, None, 0)), in_axes=(0, None, 0))(
        need.reshape(2, 3), -1.0, x.reshape(2, 3))
    np.testing.assert_array_equal(out2.reshape(-1), np.where(need, x**2, -1.0))
    assert float(f(jnp.array(False), 7.0, 3.0)) == 7.0 and float(f(True, 7.0, 3.0)) == 9.0
    # A batch of one takes a real branch (no row loop) with the same answers.
    for b in (True, False):
        one = jax.jit(jax.vmap(f))(jnp.array([b]), -x[3:4], x[3:4])
        np.testing.assert_array_equal(one, [9.0 if b else -3.0])


def test_cost_update_on_the_used_prefix_is_bit_exact():
    """path_costs over the used slots only equals the whole-buffer doubling bit for bit."""
    rng = np.random.default_rng(0)
    Nb, B = 1024, 5
    parent = np.zeros((B, Nb), np.int32)
    edge = np.zeros((B, Nb), np.float32)
    n = np.array([1, 200, 300, 700, 1024])
    for b in range(B):
        for i in range(1, n[b]):
            parent[b, i] = rng.integers(max(0, i - 40), i)  # deep trees
        edge[b, 1:n[b]] = rng.uniform(0.1, 3.0, n[b] - 1)
    full = jax.vmap(lambda p, e: path_costs(p, e))(parent, edge)
    run = jnp.array([True, True, False, True, True])
    used = jax.jit(jax.vmap(path_costs))(parent, edge, run, jnp.asarray(n))
    for b in np.flatnonzero(run):
        np.testing.assert_array_equal(used[b], full[b])
    np.testing.assert_array_equal(path_costs(parent[2], edge[2], True, n[2]), full[2])
    # Independent check: the costs are the sums of edges to the root.
    want = np.zeros(Nb)
    for i in range(1, n[3]):
        want[i] = want[parent[3, i]] + edge[3, i]
    np.testing.assert_allclose(used[3, : n[3]], want[: n[3]], rtol=1e-5)
