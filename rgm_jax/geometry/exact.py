"""The exact segment checker (numpy, float64 with exact fallbacks) and the map's convex corners.

Obstacle region used here: the open interior of the union of the closed blocked cells and the
closed outside of the map. It differs from "the union of the open blocked cells" only on grid
lines: a segment running along the edge shared by two blocked cells (or by a blocked border
cell and the outside), or a point at a vertex whose four cells are all blocked, collides. With
per-cell open interiors a one-cell-thick wall would be porous along every internal edge, which
no planner can use (the jnp checker reports those segments as colliding). Touching an
obstacle's boundary, including passing through a pinch vertex between two diagonally adjacent
blocked cells, is free. Inputs must be finite with |coordinate| well below 2**26.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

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

