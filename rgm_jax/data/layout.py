"""A map's layout: axis-aligned obstacle rectangles (and trap bounding boxes) in the unit square,
and its rasterisation at any grid size (``rasterise``; ``maps.py`` says how cells are rounded).
The building blocks every map family draws with."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Layout(NamedTuple):
    """A map before rasterising.

    ``rects_Kx4``: float64 ``[K, 4]`` obstacle rectangles ``(x0, y0, x1, y1)`` in ``[0, 1]``,
    x as a fraction of the width, y of the height. ``traps_Tx5`` (bugtrap only, else ``[0, 5]``):
    per U-shaped trap its bounding box ``(x0, y0, x1, y1)`` and the open side (0 = left,
    1 = right, 2 = top, 3 = bottom).
    """

    rects_Kx4: np.ndarray
    traps_Tx5: np.ndarray


def _span(lo: np.ndarray, hi: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell index ranges ``[i0, i1)`` (int ``[K]`` each) of intervals ``[lo, hi)`` given as
    fractions of an axis of ``n`` cells: the cells whose centre lies inside, or the one cell
    holding the middle when no centre does."""
    i0 = np.clip(np.floor(lo * n + 0.5), 0, n).astype(np.int64)
    i1 = np.clip(np.floor(hi * n + 0.5), 0, n).astype(np.int64)
    mid = np.clip(np.floor(0.5 * (lo + hi) * n), 0, n - 1).astype(np.int64)
    thin = i1 <= i0
    return np.where(thin, mid, i0), np.where(thin, mid + 1, i1)


def rasterise(layout: Layout, H: int, W: int | None = None) -> np.ndarray:
    """The layout's obstacles on an ``H x W`` grid: bool ``[H, W]``, True = obstacle."""
    W = H if W is None else W
    if H < 1 or W < 1:
        raise ValueError(f"map size must be positive, got {H} x {W}")
    occ = np.zeros((H, W), bool)
    r = np.asarray(layout.rects_Kx4, np.float64).reshape(-1, 4)
    c0, c1 = _span(r[:, 0], r[:, 2], W)
    r0, r1 = _span(r[:, 1], r[:, 3], H)
    for a, b, c, d in zip(r0, r1, c0, c1, strict=True):
        occ[a:b, c:d] = True
    return occ


def trap_interior(layout: Layout, H: int, W: int | None = None) -> np.ndarray:
    """Free cells inside a bug trap's bounding box: bool ``[H, W]`` (all False without traps).

    The paper's bug-trap problems start inside the trap: a planner must find the way out
    through the mouth, which uniform sampling does slowly."""
    W = H if W is None else W
    occ = rasterise(layout, H, W)
    xc = (np.arange(W) + 0.5) / W
    yc = (np.arange(H) + 0.5) / H
    inside = np.zeros((H, W), bool)
    for x0, y0, x1, y1, _ in np.asarray(layout.traps_Tx5, np.float64).reshape(-1, 5):
        inside |= ((yc[:, None] > y0) & (yc[:, None] < y1)) & ((xc[None] > x0) & (xc[None] < x1))
    return inside & ~occ


def rect(x0: float, y0: float, x1: float, y1: float) -> list[float]:
    return [min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)]


def wall(along: str, at: float, lo: float, hi: float, t: float) -> list[float]:
    """A wall of thickness ``t`` centred on the line ``y = at`` (``along="x"``, a horizontal
    wall from x = lo to hi) or ``x = at`` (``along="y"``, vertical)."""
    if along == "x":
        return rect(lo, at - t / 2, hi, at + t / 2)
    return rect(at - t / 2, lo, at + t / 2, hi)


def pieces(lo: float, hi: float, holes: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """``[lo, hi]`` minus the (disjoint) open ``holes``: the solid stretches of a wall."""
    out, cur = [], lo
    for a, b in sorted(holes):
        if a > cur:
            out.append((cur, a))
        cur = max(cur, b)
    if hi > cur:
        out.append((cur, hi))
    return out


def no_traps() -> np.ndarray:
    return np.zeros((0, 5))

