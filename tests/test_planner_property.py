"""Property: whatever maps, starts and goals come in, plan_batch refuses exactly the invalid
ones (a start or goal off the map or in an obstacle, as checked here on the host) with a
ValueError that names the input, and for valid ones returns, for every problem, a
collision-free path from the start to the goal whose length is its cost (never below the
exact optimum), or ``success = False`` with no path and an infinite cost; a start that reaches
the goal itself (within ``goal_radius``, the segment free with a little clearance: the
planner's collision check keeps 1e-5 cell from obstacles and the map's edge, docs/planner.md,
"Collisions") is solved, at iteration 0. (Whether a longer free problem is solved within the
budget is a matter of chance, so it is not asserted here.)"""

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rgm_jax import geometry
from rgm_jax.planner import PlannerConfig, plan_batch

B, N = 3, 16  # fixed shapes: one compile per algorithm for every example
CFGS = {a: PlannerConfig(algorithm=a, iterations=300, max_nodes=301, step=3.0)
        for a in ("rrt_star", "hrrt_star")}
coord = st.floats(-1.0, N + 1.0, allow_nan=False, width=32)
point = st.tuples(coord, coord)


def _placeable(occ_BxNxN, p_Bx2) -> bool:
    """Every point on the map and in a free cell (cell = floor of x, y)."""
    x, y = p_Bx2[:, 0], p_Bx2[:, 1]
    if not np.all((x >= 0) & (x < N) & (y >= 0) & (y < N)):
        return False
    return not occ_BxNxN[np.arange(len(p_Bx2)), y.astype(int), x.astype(int)].any()


def _clear_segment(occ_NxN, a_2, b_2, margin=1e-3) -> bool:
    """The segment a -> b free with ``margin`` to spare: both ends ``margin`` inside the map and
    from every obstacle cell, and the segment and its two copies shifted by ``margin`` either
    side free (the exact check)."""
    a, b = np.asarray(a_2, np.float64), np.asarray(b_2, np.float64)
    if min(*a, *b, *(N - a), *(N - b)) < margin:
        return False
    for x, y in (a, b):  # both ends at least margin from every blocked cell
        for i in range(max(int(y) - 1, 0), min(int(y) + 2, N)):
            for j in range(max(int(x) - 1, 0), min(int(x) + 2, N)):
                gap = np.hypot(max(j - x, 0.0, x - j - 1), max(i - y, 0.0, y - i - 1))
                if occ_NxN[i, j] and gap < margin:
                    return False
    d = b - a
    n = np.array([-d[1], d[0]]) / max(np.hypot(*d), 1e-12) * margin
    ends = [(a + o, b + o) for o in (0 * n, n, -n)]
    return all(geometry.segments_free_np(occ_NxN, p[None], q[None])[0] for p, q in ends)


@pytest.mark.slow  # 30 examples, a planner program per algorithm
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(density=st.floats(0.0, 0.6), seed=st.integers(0, 2**31 - 1),
       starts=st.lists(point, min_size=B, max_size=B), goals=st.lists(point, min_size=B,
                                                                      max_size=B),
       alg=st.sampled_from(sorted(CFGS)),
       heur=arrays(np.float32, (B, 8, 8), elements=st.floats(0, 1, width=32)))
def test_every_result_is_a_valid_path_or_a_clean_failure(density, seed, starts, goals, alg,
                                                         heur):
    rng = np.random.default_rng(seed)
    occ = rng.random((B, N, N)) < density
    start, goal = np.array(starts, np.float64), np.array(goals, np.float64)
    if seed % 2:  # half the examples: starts and goals moved into free cells, so they plan
        for b in range(B):
            free = np.argwhere(~occ[b])
            if len(free) >= 2:
                (r0, c0), (r1, c1) = free[rng.choice(len(free), 2, replace=False)]
                start[b], goal[b] = (c0 + 0.5, r0 + 0.5), (c1 + 0.5, r1 + 0.5)
    valid = _placeable(occ, start) and _placeable(occ, goal)
    try:
        res = jax.device_get(plan_batch(occ, start, goal, heur if alg != "rrt_star" else None,
                                        jax.random.split(jax.random.key(seed % 1000), B),
                                        CFGS[alg]))
    except ValueError as e:  # refused: only invalid input, and it must say which and why
        assert not valid, f"valid input refused: {e}"
        assert any(w in str(e) for w in ("start", "goal")), str(e)
        event("refused")
        return
    assert valid, "a start or goal off the map or in an obstacle was accepted"
    event(f"planned, {int(res.success.sum())} of {B} solved")
    for b in range(B):
        reach = (np.hypot(*(goal[b] - start[b])) <= CFGS[alg].goal_radius - 1e-3
                 and _clear_segment(occ[b], start[b], goal[b]))
        if not res.success[b]:
            assert res.path_len[b] == 0 and np.isinf(res.cost[b])
            assert not reach, "not solved, though the start reaches the goal itself"
            continue
        assert res.first_iter[b] == 0 or not reach, "the start reaches the goal: iteration 0"
        L = int(res.path_len[b])
        p = res.path[b, :L].astype(np.float64)
        np.testing.assert_allclose(p[0], start[b], atol=1e-4)
        np.testing.assert_allclose(p[-1], goal[b], atol=1e-4)
        assert geometry.segments_free_np(occ[b], p[:-1], p[1:]).all(), "path through a wall"
        assert np.linalg.norm(np.diff(p, axis=0), axis=1).sum() == pytest.approx(
            float(res.cost[b]), rel=1e-4)
        opt = geometry.optimal_cost(occ[b], start[b], goal[b])[0]
        assert float(res.cost[b]) >= opt - 1e-3, "shorter than the exact optimum"
