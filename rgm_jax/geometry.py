"""Grid geometry: segment-vs-grid collision (jnp), distance fields and exact optima (numpy/scipy).

Conventions (docs/ARCHITECTURE.md): ``occ[H, W]`` is bool, True = obstacle. A point is
``(x, y)`` in cell units, x along columns, y along rows; cell ``(r, c)`` covers
``[c, c+1) x [r, r+1)``. Everything outside ``[0, W] x [0, H]`` is obstacle.

A segment *collides* when it meets the open interior of an obstacle cell (or of the outside), or
runs along the edge shared by two of them (the obstacle region is the interior of the union of
the closed obstacle cells and the outside). Touching an obstacle's edge or corner, or passing a
pinch vertex between two diagonal obstacle cells, is free in exact arithmetic; the jnp checker
widens every obstacle cell by ``SEGMENT_TOL`` cells so float32 rounding can only make it more
cautious, never call a colliding segment free.
"""

from __future__ import annotations

import functools
import math
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

SEGMENT_TOL = 1e-5  # cells; float32 rounding on coordinates < 4096 stays well below this


# ---------------------------------------------------------------------------------------------
# jnp: vectorised segment collision
# ---------------------------------------------------------------------------------------------


def window_size(max_len: float) -> int:
    """Cells per axis that a segment of length <= max_len can touch.

    The 1e-4 covers the checker's length slack, the SEGMENT_TOL widening on both sides and the
    float32 length rounding, so a max_len just below an integer still gets the extra cell.
    """
    return int(math.ceil(max_len + 1e-4)) + 1


def segment_free(occ_HxW: jax.Array, p0_2: jax.Array, p1_2: jax.Array, max_len: float) -> jax.Array:
    """True when the segment p0-p1 misses the interior of every obstacle cell.

    Exact separating-axis test against every cell of the segment's bounding window (a static
    ``w x w`` window, ``w = window_size(max_len)``). Segments longer than ``max_len`` cannot be
    checked in that window and are reported as colliding (conservative).
    """
    H, W = occ_HxW.shape
    w = window_size(max_len)
    p0 = p0_2.astype(jnp.float32)
    p1 = p1_2.astype(jnp.float32)
    lo = jnp.minimum(p0, p1)
    hi = jnp.maximum(p0, p1)
    d = p1 - p0
    length = jnp.sqrt(jnp.sum(d * d))
    # start the window at the widened low edge: a float64 caller's 2.99999999 arrives as 3.0f,
    # and the widened cell 2 must still be in the window
    c0 = jnp.floor(lo[0] - SEGMENT_TOL).astype(jnp.int32)
    r0 = jnp.floor(lo[1] - SEGMENT_TOL).astype(jnp.int32)
    cs = c0 + jnp.arange(w, dtype=jnp.int32)  # [w]
    rs = r0 + jnp.arange(w, dtype=jnp.int32)  # [w]
    inside = (cs[None, :] >= 0) & (cs[None, :] < W) & (rs[:, None] >= 0) & (rs[:, None] < H)
    blocked = jnp.where(
        inside, occ_HxW[jnp.clip(rs, 0, H - 1)[:, None], jnp.clip(cs, 0, W - 1)[None, :]], True
    )  # [w(r), w(c)]
    t = SEGMENT_TOL
    csf = cs.astype(jnp.float32)
    rsf = rs.astype(jnp.float32)
    x_overlap = (hi[0] > csf - t) & (lo[0] < csf + 1 + t)  # [w]
    y_overlap = (hi[1] > rsf - t) & (lo[1] < rsf + 1 + t)  # [w]
    # Signed distance of the cell's corners to the segment's line, relative to p0 so that the
    # rounding error does not grow with the map size.
    safe_len = jnp.maximum(length, 1e-12)
    nx, ny = -d[1] / safe_len, d[0] / safe_len
    ex = csf - p0[0]  # corner x offsets: ex and ex + 1
    ey = rsf - p0[1]
    sx0, sx1 = nx * ex, nx * (ex + 1)  # [w]
    sy0, sy1 = ny * ey, ny * (ey + 1)
    s_min = jnp.minimum(sx0, sx1)[None, :] + jnp.minimum(sy0, sy1)[:, None]
    s_max = jnp.maximum(sx0, sx1)[None, :] + jnp.maximum(sy0, sy1)[:, None]
    line_hits = (s_min < t) & (s_max > -t)
    line_hits = line_hits | (length < 1e-9)  # a point: the bounding box test alone decides
    hit = blocked & y_overlap[:, None] & x_overlap[None, :] & line_hits
    too_long = length > max_len + 1e-6
    return ~(jnp.any(hit) | too_long)


def segments_free(
    occ_HxW: jax.Array, p0_Nx2: jax.Array, p1_Nx2: jax.Array, max_len: float
) -> jax.Array:
    """``segment_free`` over N segments against one grid: bool ``[N]``."""
    return jax.vmap(segment_free, in_axes=(None, 0, 0, None))(occ_HxW, p0_Nx2, p1_Nx2, max_len)


def point_free(occ_HxW: jax.Array, p_2: jax.Array) -> jax.Array:
    """True when the point lies in the map and in a free cell."""
    H, W = occ_HxW.shape
    c = jnp.floor(p_2[0]).astype(jnp.int32)
    r = jnp.floor(p_2[1]).astype(jnp.int32)
    inside = (p_2[0] >= 0) & (p_2[1] >= 0) & (p_2[0] <= W) & (p_2[1] <= H)
    inside = inside & (c >= 0) & (c < W) & (r >= 0) & (r < H)
    return inside & ~occ_HxW[jnp.clip(r, 0, H - 1), jnp.clip(c, 0, W - 1)]


# ---------------------------------------------------------------------------------------------
# numpy / scipy: exact float64 segment checks, visibility-graph optima, distance fields
# ---------------------------------------------------------------------------------------------
#
# Obstacle region used here: the open interior of the union of the closed blocked cells and the
# closed outside of the map. It differs from "the union of the open blocked cells" only on grid
# lines: a segment running along the edge shared by two blocked cells (or by a blocked border
# cell and the outside), or a point at a vertex whose four cells are all blocked, collides. With
# per-cell open interiors a one-cell-thick wall would be porous along every internal edge, which
# no planner can use (the jnp checker reports those segments as colliding). Touching an
# obstacle's boundary, including passing through a pinch vertex between two diagonally adjacent
# blocked cells, is free. Inputs must be finite with |coordinate| well below 2**26.

_EPS64 = 2.0**-53
_ORIENT_ERR = (3.0 + 16.0 * _EPS64) * _EPS64  # Shewchuk's ccwerrboundA for orient2d
_SPLITTER = 134217729.0  # 2**27 + 1 (Dekker split)
_CHUNK_ENTRIES = 1 << 19  # segments x strips per vectorised block (bounds temporary memory)


def _diff_is_exact(a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """True where ``s = fl(a - b)`` has no rounding error (Shewchuk's Two-Diff tail is 0)."""
    bv = a - s
    av = s + bv
    return ((a - av) + (bv - b)) == 0.0


def _prod_is_exact(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """True where ``p = fl(a * b)`` has no rounding error (Dekker's Two-Product tail is 0)."""
    c = _SPLITTER * a
    ahi = c - (c - a)
    alo = a - ahi
    c = _SPLITTER * b
    bhi = c - (c - b)
    blo = b - bhi
    err3 = ((p - ahi * bhi) - alo * bhi) - ahi * blo
    return (alo * blo - err3) == 0.0


def _floor_y_at(
    x0_N: np.ndarray, y0_N: np.ndarray, x1_N: np.ndarray, y1_N: np.ndarray, k_N: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``floor(y(k))`` and ``y(k) is integer`` on the line p0-p1 at abscissae ``k``.

    All inputs float64 ``[N]`` with ``x1 > x0`` and integer-valued ``k``. ``y(k)`` is never
    formed exactly; instead the sign of ``orient = (m - y0) * dx - (k - x0) * dy`` (which is the
    sign of ``m - y(k)``) is decided for the nearest integer ``m`` of a float estimate:
    Shewchuk's static filter settles almost all entries, an error-free-transform check settles
    exact ties with exactly representable intermediates (integer or dyadic inputs, the usual
    case for corner-to-corner segments), and ``fractions.Fraction`` settles whatever is left.
    Returns ``(floor int64 [N], is_integer bool [N])``.
    """
    dx = x1_N - x0_N
    dy = y1_N - y0_N
    a = k_N - x0_N
    m = np.rint(y0_N + a * (dy / dx))
    c = m - y0_N
    left = c * dx
    right = a * dy
    det = left - right
    sgn = np.sign(det)
    unsure = ~(np.abs(det) > _ORIENT_ERR * (np.abs(left) + np.abs(right)))
    if unsure.any():
        u = np.nonzero(unsure)[0]
        exact = (
            _diff_is_exact(x1_N[u], x0_N[u], dx[u])
            & _diff_is_exact(y1_N[u], y0_N[u], dy[u])
            & _diff_is_exact(k_N[u], x0_N[u], a[u])
            & _diff_is_exact(m[u], y0_N[u], c[u])
            & _prod_is_exact(c[u], dx[u], left[u])
            & _prod_is_exact(a[u], dy[u], right[u])
        )
        # with exact products, fl(left - right) has the exact sign already
        for i in u[~exact]:
            fx0, fy0 = Fraction(float(x0_N[i])), Fraction(float(y0_N[i]))
            fx1, fy1 = Fraction(float(x1_N[i])), Fraction(float(y1_N[i]))
            yk = fy0 + (Fraction(float(k_N[i])) - fx0) * (fy1 - fy0) / (fx1 - fx0)
            sgn[i] = float((m[i] > yk) - (m[i] < yk))
    floor_N = m.astype(np.int64) - (sgn > 0)
    return floor_N, sgn == 0


def _collide_xmajor(
    P: np.ndarray, x0_N: np.ndarray, y0_N: np.ndarray, x1_N: np.ndarray, y1_N: np.ndarray
) -> np.ndarray:
    """Exact collision of segments with ``x1 > x0``, ``|y1 - y0| <= x1 - x0`` (up to rounding),
    both endpoints in the closed map, against the padded blocked grid ``P[H+2, W+2]``
    (``P[r+1, c+1]`` = cell (r, c) blocked, border ring True): bool ``[N]``.

    The crossing-parameter walk along the dominant axis: the segment is cut at the integer x
    lines into strips; inside the strip of column c its open part spans the open y-interval
    between its end values, so it meets exactly the open cells (r, c) with r in
    [floor(y_lo), ceil(y_hi) - 1] (at most 3, slope <= 1). Those end values are either the
    exact endpoints or exact floors at the integer crossings (``_floor_y_at``). A horizontal
    segment on an integer y runs along a grid line and collides only where both cells beside
    it are blocked.
    """
    n = x0_N.shape[0]
    cs = np.floor(x0_N).astype(np.int64)
    ns = np.ceil(x1_N).astype(np.int64) - cs  # strips (columns) the open segment spans, >= 1
    K = int(ns.max())
    jK = np.arange(K)
    strip_ok = jK[None, :] < ns[:, None]  # [n, K]
    col = cs[:, None] + jK[None, :]  # [n, K]
    dy = y1_N - y0_N
    flat = dy == 0.0
    F0 = np.floor(y0_N)
    I0 = F0 == y0_N
    F1 = np.floor(y1_N)
    I1 = F1 == y1_N
    Fc = np.zeros((n, max(K - 1, 0)), np.int64)
    Ic = np.zeros((n, max(K - 1, 0)), bool)
    need = strip_ok[:, 1:] & ~flat[:, None]  # crossing j sits between strips j and j+1
    if need.any():
        rr, jj = np.nonzero(need)
        Fc[rr, jj], Ic[rr, jj] = _floor_y_at(
            x0_N[rr], y0_N[rr], x1_N[rr], y1_N[rr], (cs[rr] + 1 + jj).astype(np.float64)
        )
    ar = np.arange(n)
    FL = np.concatenate([F0.astype(np.int64)[:, None], Fc], axis=1)
    IL = np.concatenate([I0[:, None], Ic], axis=1)
    FR = np.concatenate([Fc, np.zeros((n, 1), np.int64)], axis=1)
    IR = np.concatenate([Ic, np.zeros((n, 1), bool)], axis=1)
    FR[ar, ns - 1] = F1.astype(np.int64)
    IR[ar, ns - 1] = I1
    up = (dy > 0.0)[:, None]
    rlo = np.where(up, FL, FR)
    rhi = np.where(up, FR - IR, FL - IL)  # ceil(v) - 1 == floor(v) - is_integer(v)
    fl = flat[:, None]
    rlo = np.where(fl, F0.astype(np.int64)[:, None], rlo)
    rhi = np.where(fl, (F0 - I0).astype(np.int64)[:, None], rhi)
    Hp, Wp = P.shape
    cidx = np.clip(col + 1, 0, Wp - 1)
    hit = np.zeros(n, bool)
    for q in range(3):
        r = rlo + q
        hit |= (strip_ok & (r <= rhi) & P[np.clip(r + 1, 0, Hp - 1), cidx]).any(axis=1)
    on_line = flat & I0
    if on_line.any():
        rl = np.clip(F0[on_line].astype(np.int64), 0, Hp - 2)[:, None]
        both = P[rl, cidx[on_line]] & P[rl + 1, cidx[on_line]]
        hit[on_line] |= (strip_ok[on_line] & both).any(axis=1)
    return hit


def _collide_major(
    P: np.ndarray, x0_N: np.ndarray, y0_N: np.ndarray, x1_N: np.ndarray, y1_N: np.ndarray
) -> np.ndarray:
    """``_collide_xmajor`` for x-major segments in any direction, in length-sorted chunks."""
    swap = x1_N < x0_N  # the segment is undirected: walk it left to right
    a0 = np.where(swap, x1_N, x0_N)
    b0 = np.where(swap, y1_N, y0_N)
    a1 = np.where(swap, x0_N, x1_N)
    b1 = np.where(swap, y0_N, y1_N)
    ns = np.ceil(a1) - np.floor(a0)
    order = np.argsort(ns, kind="stable")  # similar lengths per chunk: little padding
    hit = np.zeros(x0_N.shape[0], bool)
    start = 0
    while start < order.size:
        width = max(int(ns[order[min(start + 1024, order.size) - 1]]), 1)
        stop = min(order.size, start + max(1024, _CHUNK_ENTRIES // width))
        width = max(int(ns[order[stop - 1]]), 1)
        stop = min(stop, start + max(1, _CHUNK_ENTRIES // width))
        idx = order[start:stop]
        hit[idx] = _collide_xmajor(P, a0[idx], b0[idx], a1[idx], b1[idx])
        start = stop
    return hit


def _point_blocked(P: np.ndarray, x_N: np.ndarray, y_N: np.ndarray) -> np.ndarray:
    """Points (inside the closed map) in the obstacle region: every cell whose closure holds the
    point is blocked (one cell inside a cell, two on an edge, four at a vertex): bool ``[N]``."""
    fx = np.floor(x_N).astype(np.int64)
    fy = np.floor(y_N).astype(np.int64)
    cx = fx - (x_N == fx)
    ry = fy - (y_N == fy)
    return P[fy + 1, fx + 1] & P[fy + 1, cx + 1] & P[ry + 1, fx + 1] & P[ry + 1, cx + 1]


def _sampled_hit(
    P: np.ndarray, x0_N: np.ndarray, y0_N: np.ndarray, x1_N: np.ndarray, y1_N: np.ndarray
) -> np.ndarray:
    """Cheap sure-collision filter: some of 8 sample points lies inside a blocked cell with a
    1e-6 margin, far more than the float error of the sample: bool ``[N]``."""
    t = (np.arange(8) + 0.5) / 8
    x = x0_N[:, None] + t * (x1_N - x0_N)[:, None]
    y = y0_N[:, None] + t * (y1_N - y0_N)[:, None]
    fx, fy = np.floor(x), np.floor(y)
    inner = (x - fx > 1e-6) & (fx + 1 - x > 1e-6) & (y - fy > 1e-6) & (fy + 1 - y > 1e-6)
    Hp, Wp = P.shape
    r = np.clip(fy.astype(np.int64) + 1, 0, Hp - 1)
    c = np.clip(fx.astype(np.int64) + 1, 0, Wp - 1)
    return (inner & P[r, c]).any(axis=1)


def segments_free_np(occ_HxW: np.ndarray, p0_Nx2: np.ndarray, p1_Nx2: np.ndarray) -> np.ndarray:
    """Exact float64 collision check of N segments of any length: bool ``[N]``, True = free.

    ``occ_HxW`` bool (True = obstacle); ``p0_Nx2``, ``p1_Nx2`` float ``[N, 2]`` as ``(x, y)``.
    A segment is free iff it misses the obstacle region (open interior of the union of the closed
    blocked cells and the closed outside; see the section comment above), decided exactly for the
    given float64 values. A segment with an endpoint outside ``[0, W] x [0, H]`` (or non-finite)
    collides. Cost is linear in the segments' extent along their dominant axis.
    """
    occ = np.asarray(occ_HxW, dtype=bool)
    H, W = occ.shape
    p0 = np.asarray(p0_Nx2, dtype=np.float64).reshape(-1, 2)
    p1 = np.asarray(p1_Nx2, dtype=np.float64).reshape(-1, 2)
    if p0.shape != p1.shape:
        raise ValueError(f"p0_Nx2 {p0.shape} and p1_Nx2 {p1.shape} differ in shape")
    P = np.pad(occ, 1, constant_values=True)
    x0, y0, x1, y1 = p0[:, 0], p0[:, 1], p1[:, 0], p1[:, 1]
    with np.errstate(invalid="ignore"):
        inside = (
            (x0 >= 0) & (x0 <= W) & (y0 >= 0) & (y0 <= H)
            & (x1 >= 0) & (x1 <= W) & (y1 >= 0) & (y1 <= H)
        )  # fmt: skip
    free = np.zeros(x0.shape[0], bool)
    dx = np.abs(x1 - x0)
    dy = np.abs(y1 - y0)
    point = inside & (x0 == x1) & (y0 == y1)
    if point.any():
        free[point] = ~_point_blocked(P, x0[point], y0[point])
    todo = inside & ~point
    long = np.nonzero(todo & (dx + dy > 4.0))[0]  # long segments in clutter: most fail fast
    if long.size:
        todo[long[_sampled_hit(P, x0[long], y0[long], x1[long], y1[long])]] = False
    xm = todo & (dx >= dy)
    if xm.any():
        free[xm] = ~_collide_major(P, x0[xm], y0[xm], x1[xm], y1[xm])
    ym = todo & ~(dx >= dy)
    if ym.any():  # transpose: rows become the dominant axis
        free[ym] = ~_collide_major(P.T, y0[ym], x0[ym], y1[ym], x1[ym])
    return free


def segment_free_np(occ_HxW: np.ndarray, p0_2: np.ndarray, p1_2: np.ndarray) -> bool:
    """``segments_free_np`` for one segment ``p0_2``-``p1_2`` (float ``[2]`` each)."""
    return bool(segments_free_np(occ_HxW, np.reshape(p0_2, (1, 2)), np.reshape(p1_2, (1, 2)))[0])


def _corner_table(occ_HxW: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Convex corners ``xy [V, 2]`` and, per corner, the quadrant ``(qx, qy) int [V]`` (each
    +-1) of its single blocked cell, ``(0, 0)`` for a pinch vertex."""
    P = np.pad(np.asarray(occ_HxW, dtype=bool), 1, constant_values=True)
    # the four cells around vertex (x=j, y=i): up-left, up-right, down-left, down-right
    ul, ur, dl, dr = P[:-1, :-1], P[:-1, 1:], P[1:, :-1], P[1:, 1:]
    n = ul.astype(np.int8) + ur + dl + dr
    single = n == 1
    pinch = (n == 2) & ((ul & dr) | (ur & dl))
    ii, jj = np.nonzero(single | pinch)
    qx = np.where(ur | dr, 1, -1)[ii, jj] * single[ii, jj]
    qy = np.where(dl | dr, 1, -1)[ii, jj] * single[ii, jj]
    return np.stack([jj, ii], axis=1).astype(np.float64), qx, qy


def convex_corners(occ_HxW: np.ndarray) -> np.ndarray:
    """Grid vertices where shortest paths may bend: float64 ``[V, 2]`` as ``(x, y)``.

    A vertex qualifies with exactly one of its four incident cells blocked (an obstacle corner
    poking into free space) or exactly two diagonally opposite ones (a pinch). Outside cells
    count as blocked, so vertices on the map boundary never qualify.
    """
    return _corner_table(occ_HxW)[0]


def _free_point(occ_HxW: np.ndarray, p_2: np.ndarray, name: str) -> np.ndarray:
    """``p_2`` as float64 ``[2]``; ValueError naming ``name`` if it is not a free map point."""
    H, W = occ_HxW.shape
    p = np.asarray(p_2, dtype=np.float64).reshape(-1)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite (x, y) pair, got {p_2!r}")
    if not (0.0 <= p[0] <= W and 0.0 <= p[1] <= H):
        raise ValueError(f"{name}={p.tolist()} is outside the map [0, {W}] x [0, {H}]")
    if not segment_free_np(occ_HxW, p, p):
        raise ValueError(f"{name}={p.tolist()} lies in an obstacle cell")
    return p


def _cells_holding(occ_HxW: np.ndarray, p_2: np.ndarray) -> list[tuple[int, int]]:
    """Free cells ``(r, c)`` whose closure contains the free point ``p_2`` (1, 2 or 4)."""
    H, W = occ_HxW.shape
    fx, fy = math.floor(p_2[0]), math.floor(p_2[1])
    cols = {fx, fx - 1} if fx == p_2[0] else {fx}
    rows = {fy, fy - 1} if fy == p_2[1] else {fy}
    return [
        (r, c)
        for r in sorted(rows)
        for c in sorted(cols)
        if 0 <= r < H and 0 <= c < W and not occ_HxW[r, c]
    ]


# Distance fields run Dijkstra on the half-cell lattice: node (a, b) is the point (b / 2, a / 2),
# a in [0, 2H], b in [0, 2W], i.e. cell centres (odd, odd), grid vertices (even, even) and edge
# midpoints. Exact geodesics bend at vertices, run along obstacle edges and squeeze through
# pinches; a graph over cell centres only cannot follow them and comes out up to ~28 % too long
# on random 30 % maps, while this lattice stays within the 16-connected angular error.
_MOVES = np.array(
    [(0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1),
     (1, 2), (2, 1), (-1, 2), (-2, 1), (1, -2), (2, -1), (-1, -2), (-2, -1)],
    dtype=np.int64,
)  # fmt: skip  # (da, db) in half cells: 16-connected
_MOVE_LEN = 0.5 * np.hypot(_MOVES[:, 0], _MOVES[:, 1])
_SEED_R = 4  # half cells: seed the lattice nodes within 2 cells of the source exactly


def _segment_atoms(p0_2: np.ndarray, p1_2: np.ndarray) -> list[tuple[tuple[int, int], ...]]:
    """Cell sets ``((r, c), ...)`` such that the segment collides iff some set is all blocked.

    Crossing-parameter walk with float midpoints: each piece between consecutive grid-line
    crossings either crosses one cell's interior (a 1-cell set) or runs along a grid line (the
    2 cells beside it). Exact when every crossing parameter and midpoint is exact (half-cell
    lattice moves); for other segments a vertex-grazing piece may name the wrong one of two
    diagonal cells. Ignores the outside region and the endpoint-only vertex case.
    """
    d = p1_2 - p0_2
    ts = {0.0, 1.0}
    for ax in range(2):
        if d[ax] != 0.0:
            lo, hi = sorted((p0_2[ax], p1_2[ax]))
            ts.update((k - p0_2[ax]) / d[ax] for k in range(math.ceil(lo), math.floor(hi) + 1))
    ts = sorted(t for t in ts if 0.0 <= t <= 1.0)
    atoms = []
    for ta, tb in zip(ts[:-1], ts[1:], strict=True):
        mx, my = p0_2 + 0.5 * (ta + tb) * d
        fx, fy = math.floor(mx), math.floor(my)
        if mx == fx:
            atoms.append(((fy, fx - 1), (fy, fx)))
        elif my == fy:
            atoms.append(((fy - 1, fx), (fy, fx)))
        else:
            atoms.append(((fy, fx),))
    return atoms


@functools.cache
def _move_atoms(pa: int, pb: int, k: int) -> tuple[tuple[tuple[int, int], ...], ...]:
    """``_segment_atoms`` of lattice move ``k`` from a node of parity ``(pa, pb)``, as cell
    offsets from the node's base cell ``(a // 2, b // 2)``."""
    da, db = (int(v) for v in _MOVES[k])
    p0 = np.array([pb / 2, pa / 2])
    return tuple(dict.fromkeys(_segment_atoms(p0, p0 + [db / 2, da / 2])))


def _lattice_valid(occ_HxW: np.ndarray) -> np.ndarray:
    """bool ``[2H+1, 2W+1, 16]``: lattice move ``_MOVES[k]`` from node (a, b) is collision-free
    (exact; checked against ``segments_free_np`` in the tests)."""
    occ = np.asarray(occ_HxW, dtype=bool)
    H, W = occ.shape
    pad = 3
    B = np.pad(occ, pad, constant_values=True)  # the outside acts as blocked cells
    NA, NB = 2 * H + 1, 2 * W + 1
    valid = np.zeros((NA, NB, len(_MOVES)), bool)
    for pa in (0, 1):
        for pb in (0, 1):
            ni, nj = H + 1 - pa, W + 1 - pb  # nodes a = pa + 2 i, b = pb + 2 j
            for k in range(len(_MOVES)):
                hit = np.zeros((ni, nj), bool)
                for atom in _move_atoms(pa, pb, k):
                    allb = np.ones((ni, nj), bool)
                    for dr, dc in atom:
                        allb &= B[pad + dr : pad + dr + ni, pad + dc : pad + dc + nj]
                    hit |= allb
                valid[pa::2, pb::2, k] = ~hit
    aa = np.arange(NA)[:, None, None] + _MOVES[:, 0]
    bb = np.arange(NB)[None, :, None] + _MOVES[:, 1]
    return valid & (aa >= 0) & (aa < NA) & (bb >= 0) & (bb < NB)


def _seeds(occ_HxW: np.ndarray, src_2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lattice nodes within ``_SEED_R`` half cells of ``src_2`` that it sees: flat index ``[S]``
    and exact distance ``[S]``."""
    H, W = occ_HxW.shape
    NA, NB = 2 * H + 1, 2 * W + 1
    a0, b0 = round(2 * src_2[1]), round(2 * src_2[0])
    aa, bb = np.mgrid[
        max(a0 - _SEED_R, 0) : min(a0 + _SEED_R + 1, NA),
        max(b0 - _SEED_R, 0) : min(b0 + _SEED_R + 1, NB),
    ]
    aa, bb = aa.ravel(), bb.ravel()
    pts = np.stack([bb / 2, aa / 2], axis=1)
    vis = segments_free_np(occ_HxW, np.broadcast_to(src_2, pts.shape), pts)
    d = np.hypot(pts[:, 0] - src_2[0], pts[:, 1] - src_2[1])
    return (aa * NB + bb)[vis], d[vis]


def _lattice_dijkstra(
    occ_HxW: np.ndarray, srcs: list[np.ndarray], predecessors: bool = False
) -> tuple[np.ndarray, np.ndarray | None]:
    """Dijkstra on the half-cell lattice from each source point.

    One virtual node per source, with edges to its seed nodes only (so it is no shortcut).
    Returns ``dist [S, (2H+1) * (2W+1)]`` (row-major lattice) and, if asked,
    ``pred [S, n + S]`` (csgraph's convention; the virtual node of source s is ``n + s``).
    """
    H, W = occ_HxW.shape
    NB = 2 * W + 1
    n = (2 * H + 1) * NB
    valid = _lattice_valid(occ_HxW).reshape(n, len(_MOVES))
    # rows of a CSR are the nodes in order and each row lists its moves in order, so the arrays
    # are built without a sort
    dst = np.arange(n)[:, None] + (_MOVES[:, 0] * NB + _MOVES[:, 1])[None, :]
    indices = [dst[valid]]
    data = [np.broadcast_to(_MOVE_LEN, valid.shape)[valid]]
    counts = [valid.sum(axis=1)]
    for src in srcs:
        idx, d = _seeds(occ_HxW, src)
        indices.append(idx)
        data.append(d)
        counts.append(np.array([idx.size]))
    indptr = np.concatenate([[0], np.cumsum(np.concatenate(counts))])
    m = n + len(srcs)
    # csgraph drops explicit zeros: a source on a lattice node is seeded at 1e-300, reset below
    data_all = np.maximum(np.concatenate(data), 1e-300)
    graph = scipy.sparse.csr_matrix((data_all, np.concatenate(indices), indptr), shape=(m, m))
    out = scipy.sparse.csgraph.dijkstra(
        graph, directed=True, indices=np.arange(n, m), return_predecessors=predecessors
    )
    dist, pred = out if predecessors else (out, None)
    dist = dist[:, :n]
    dist[dist < 1e-290] = 0.0
    return dist, pred


def _centres_of(dist_L: np.ndarray, H: int, W: int) -> np.ndarray:
    """Cell-centre values ``[H, W]`` of a row-major lattice field ``[(2H+1) * (2W+1)]``."""
    return dist_L.reshape(2 * H + 1, 2 * W + 1)[1::2, 1::2].copy()


def distance_field(occ_HxW: np.ndarray, src_xy: np.ndarray) -> np.ndarray:
    """Geodesic distance from the point ``src_xy`` to the centre of every cell: float64 ``[H, W]``.

    ``inf`` for obstacle cells and cells not reachable from ``src_xy``. Dijkstra with
    16-connected moves ((+-1, 0), (0, +-1), (+-1, +-1), (+-1, +-2), (+-2, +-1)) on the half-cell
    lattice of cell centres, grid vertices and edge midpoints (moves whose segments are
    collision-free, decided exactly), seeded with the exact distance from ``src`` to the lattice
    nodes within 2 cells that it sees.

    Error vs the exact geodesic (``optimal_cost`` to the centre): every value is the length of an
    actual collision-free path, so it is never below it. It is above it by at most
    ``1 / cos(atan(1/2) / 2) - 1 = 2.7 %`` in open space (the widest angle between two
    16-connected moves is atan(1/2)); near obstacles, where the exact path bends at vertices
    that are lattice nodes, measured <= 2.5 % on random 30 % maps. (A graph over cell centres
    only cannot pass along obstacle edges or through pinches: up to ~28 % too long there.)
    Reachability is exact. Raises ValueError if ``src_xy`` is outside the map or in an obstacle.
    """
    occ = np.asarray(occ_HxW, dtype=bool)
    H, W = occ.shape
    src = _free_point(occ, src_xy, "src_xy")
    return _centres_of(_lattice_dijkstra(occ, [src])[0][0], H, W)


def optimal_cost(
    occ_HxW: np.ndarray, start_xy: np.ndarray, goal_xy: np.ndarray
) -> tuple[float, np.ndarray]:
    """Exact shortest collision-free path from ``start_xy`` to ``goal_xy`` (float ``[2]`` each).

    Returns ``(cost, path [P, 2])`` with ``path[0] = start``, ``path[-1] = goal``, or
    ``(math.inf, empty [0, 2])`` if the goal is unreachable. Dijkstra on the visibility graph of
    start, goal and ``convex_corners`` (a shortest path bends only there), with edges checked by
    ``segments_free_np``. Pruning that keeps every shortest path:

    * ``ub`` = length of the ``distance_field`` lattice path to the goal, a real path, so the
      optimum is ``<= ub``; nodes and edges whose Euclidean lower bound through them exceeds
      ``ub`` cannot be on a shortest path;
    * an edge must be tangent at each of its single-corner ends: a taut path turns around the
      blocked cell, so an edge whose extension past the corner runs into that cell is useless.

    Raises ValueError naming the argument if start or goal is outside the map or in an obstacle.
    """
    occ = np.asarray(occ_HxW, dtype=bool)
    s = _free_point(occ, start_xy, "start_xy")
    g = _free_point(occ, goal_xy, "goal_xy")
    if segment_free_np(occ, s, g):
        return math.hypot(*(g - s)), np.stack([s, g])
    # a real path: lattice path from s to a node the goal sees, then the hop to the goal
    idx, hop = _seeds(occ, g)
    ub = float(np.min(_lattice_dijkstra(occ, [s])[0][0][idx] + hop, initial=math.inf))
    if not math.isfinite(ub):
        return math.inf, np.zeros((0, 2))
    ub += 1e-9 * max(1.0, ub)  # the float sums above may round either way
    xy, qx, qy = _corner_table(occ)
    ds = np.hypot(*(xy - s).T)
    dg = np.hypot(*(xy - g).T)
    keep = (ds + dg <= ub) & ~np.all(xy == s, axis=1) & ~np.all(xy == g, axis=1)
    nodes = np.concatenate([s[None], g[None], xy[keep]])
    qx = np.concatenate([[0, 0], qx[keep]])
    qy = np.concatenate([[0, 0], qy[keep]])
    ds = np.concatenate([[0.0, math.hypot(*(g - s))], ds[keep]])
    dg = np.concatenate([[math.hypot(*(g - s)), 0.0], dg[keep]])
    n = nodes.shape[0]
    ii, jj, ww = [], [], []
    for i in range(n - 1):  # one row of pairs (i, j > i) at a time bounds memory at O(n)
        j = np.arange(i + 1, n)
        e = nodes[j] - nodes[i]
        d = np.hypot(e[:, 0], e[:, 1])
        ok = np.minimum(ds[i] + d + dg[j], ds[j] + d + dg[i]) <= ub
        sx, sy = np.sign(e[:, 0]), np.sign(e[:, 1])
        ok &= ~((qx[j] != 0) & (sx == qx[j]) & (sy == qy[j]))  # extension past j into its cell
        if qx[i] != 0:
            ok &= ~((-sx == qx[i]) & (-sy == qy[i]))  # extension past i into its cell
        ii.append(np.full(int(ok.sum()), i))
        jj.append(j[ok])
        ww.append(d[ok])
    ii, jj, ww = np.concatenate(ii), np.concatenate(jj), np.concatenate(ww)
    vis = segments_free_np(occ, nodes[ii], nodes[jj])
    graph = scipy.sparse.csr_matrix((ww[vis], (ii[vis], jj[vis])), shape=(n, n))
    dist, pred = scipy.sparse.csgraph.dijkstra(
        graph, directed=False, indices=0, return_predecessors=True
    )
    if not math.isfinite(dist[1]):  # cannot happen while ub is a real path; be safe anyway
        return math.inf, np.zeros((0, 2))
    path = [1]
    while path[-1] != 0:
        path.append(int(pred[path[-1]]))
    return float(dist[1]), nodes[path[::-1]]


def corridor(
    occ_HxW: np.ndarray, start_xy: np.ndarray, goal_xy: np.ndarray, eps: float
) -> np.ndarray:
    """Near-optimal corridor: bool ``[H, W]``, the discretised set P* of the paper.

    The free cells x with ``d_s(x) + d_g(x) <= (1 + eps) * min_y (d_s(y) + d_g(y))``, where
    ``d_s``, ``d_g`` are ``distance_field`` from start and goal: the cells whose centre lies on
    a path within a factor ``1 + eps`` of the best path through any cell centre. Always
    included as well: the free cells holding start and goal, and the free cells crossed by one
    minimising lattice path through the best centre (those on it meet the bound or come within
    a cell of it), so the set holds an 8-connected chain from the start cell to the goal cell.
    If the goal is unreachable only the start and goal cells are set. ``eps >= 0``; a larger
    ``eps`` gives a superset. Raises ValueError for bad start, goal or eps.
    """
    occ = np.asarray(occ_HxW, dtype=bool)
    H, W = occ.shape
    s = _free_point(occ, start_xy, "start_xy")
    g = _free_point(occ, goal_xy, "goal_xy")
    if not eps >= 0.0:
        raise ValueError(f"eps must be >= 0, got {eps}")
    dist, pred = _lattice_dijkstra(occ, [s, g], predecessors=True)
    total = _centres_of(dist[0], H, W) + _centres_of(dist[1], H, W)
    out = np.zeros((H, W), bool)
    best = float(total.min())
    if math.isfinite(best):
        out |= total <= (1.0 + eps) * best
        NB = 2 * W + 1
        n = (2 * H + 1) * NB
        r, c = np.unravel_index(int(np.argmin(total)), total.shape)
        mid = (2 * r + 1) * NB + 2 * c + 1
        for k, src in enumerate((s, g)):
            cur = mid
            while True:
                prv = int(pred[k, cur])
                p1 = np.array([cur % NB / 2, cur // NB / 2])
                p0 = src if prv >= n else np.array([prv % NB / 2, prv // NB / 2])
                for atom in _segment_atoms(p0, p1):
                    for rr, cc in atom:
                        if 0 <= rr < H and 0 <= cc < W and not occ[rr, cc]:
                            out[rr, cc] = True
                if prv >= n:  # reached the seed hop from the source point itself
                    break
                cur = prv
    for p in (s, g):
        for rr, cc in _cells_holding(occ, p):
            out[rr, cc] = True
    return out
