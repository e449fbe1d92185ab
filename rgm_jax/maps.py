"""The map families: five procedural ones and a hand-made one, pure functions of a key and a size.

Every family first draws a *layout*, a set of axis-aligned obstacle rectangles in the unit
square (x along columns, y along rows, both as fractions of the map's width and height), and
then rasterises it at the requested resolution. The layout depends on the key only, so the
same key gives the same map at 64 x 64 (the network's input) and at 201 x 201 (the paper's
planning size), just drawn with finer cells.

Rasterising (``rasterise``): a cell is an obstacle when its centre lies inside a rectangle,
i.e. each rectangle's edges are rounded to the nearest grid line. A rectangle thinner than a
cell still covers the one row (column) holding its middle, so walls never vanish at coarse
resolutions and a wall stays closed wherever the layout says it is.

Families, with the obstacle fraction measured over keys 0..199 at 64 x 64 as mean [min, max]
(``experiments/fig_map_families.py`` writes them to ``experiments/results/map_families.json``):

* ``forest``  10-30 blocks, sides 2-12 % of the map side.               9.4 % [3.4, 17.7]
* ``bugtrap`` 1-3 U-shaped traps (three walls, random orientation, sides 20-38 %, walls
  2.5-4 % thick), 3-8 small clutter blocks kept away from the traps.     5.9 % [1.8, 11.3]
* ``maze``    a perfect maze (randomised DFS) on a 5..8 x 5..8 coarse grid, walls 1/40 of
  the map thick.                                                         12.0 % [6.7, 19.5]
* ``gaps``    1-3 parallel walls crossing the map (all horizontal or all vertical), 4-8 %
  thick, each with 1-2 gaps 6-15 % wide; the first gap of each wall alternates between
  the two ends or shifts steadily across the walls.                      10.2 % [2.2, 20.6]
* ``rooms``   a 2..3 x 2..3 grid of rooms, walls 2.5-4 % thick, one door 6-12 % wide in
  every wall two rooms share.                                            7.5 % [2.6, 12.2]

Free space (4-connected components of free cells): in ``bugtrap``, ``maze``, ``gaps`` and
``rooms`` every free cell reaches every other (one component, by construction; checked on
2000 keys at 64 and fewer at 32, 48 x 80 and 201); in ``forest`` blocks may wall off a
pocket, and the largest component held >= 82 % of all cells over those keys.

Narrowest passage by construction: 6 % of the side (gaps, doors, corridors between a trap and
the border or another trap), i.e. >= 3 free cells at 64 x 64 and >= 1 at 32 x 32.

Beside them, the ``fixed`` family: eight hand-made maps (``FIXED_MAPS``, the planner
benchmark's), drawn on a 64 x 64 design grid and rasterised like any layout, so they are exact
at 64 x 64 and scaled at other sizes (a 2-cell passage at 64 is 6-7 cells at 201 and 1 at 32;
below 32 it may close). The key only picks which of the eight a draw returns; ``fixed_maps``
gives all of them by name. Sizes in design cells:

* ``wall_gap``        a 4-cell vertical wall down the middle, one 6-cell gap near the top.
* ``bug_trap``        a cup (2-cell walls, 24 x 32 cells) open to the left through a 16-cell mouth;
  its problems start inside the cup and end in the right eighth of the map (``fixed_regions``).
* ``narrow_passage``  a 6-cell vertical wall with one 2-cell passage below the middle.
* ``two_walls``       two 3-cell walls, from the top and from the bottom, each 3/4 of the height:
  an S-shaped route.
* ``forest_10/20/30`` blocks of 2..8 cells at fixed seeds until 10/20/30 % of the grid is blocked.
* ``open``            no obstacles.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

FAMILIES = ("forest", "bugtrap", "maze", "gaps", "rooms")  # the random ones, the paper's
ALL_FAMILIES = (*FAMILIES, "fixed")  # every family ``generate`` knows

MIN_PASSAGE = 0.06  # narrowest gap, door or corridor, as a fraction of the side


@dataclasses.dataclass(frozen=True)
class MapSplit:
    """Which families the model trains on and which stay unseen (the paper's split:
    train on bugtraps, gaps and rooms; test generalisation on forests and mazes)."""

    train: tuple[str, ...] = ("bugtrap", "gaps", "rooms")
    unseen: tuple[str, ...] = ("forest", "maze")

    def __post_init__(self) -> None:
        for name in (*self.train, *self.unseen):
            if name not in FAMILIES:
                raise ValueError(f"unknown map family {name!r}; the families are {FAMILIES}")
        both = set(self.train) & set(self.unseen)
        if both:
            raise ValueError(f"families {sorted(both)} are both in train and unseen")
        if not self.train:
            raise ValueError("MapSplit.train must name at least one family")


class Layout(NamedTuple):
    """A map before rasterising.

    ``rects_Kx4``: float64 ``[K, 4]`` obstacle rectangles ``(x0, y0, x1, y1)`` in ``[0, 1]``,
    x as a fraction of the width, y of the height. ``traps_Tx5`` (bugtrap only, else ``[0, 5]``):
    per U-shaped trap its bounding box ``(x0, y0, x1, y1)`` and the open side (0 = left,
    1 = right, 2 = top, 3 = bottom).
    """

    rects_Kx4: np.ndarray
    traps_Tx5: np.ndarray


# ---------------------------------------------------------------------------------------------
# keys and rasterising
# ---------------------------------------------------------------------------------------------


def _rng(key: jax.Array, family: str) -> np.random.Generator:
    """A numpy Generator determined by the typed key (and the family, so that one key does not
    draw correlated layouts in different families)."""
    key = jnp.asarray(key)
    if not jnp.issubdtype(key.dtype, jax.dtypes.prng_key) or key.shape != ():
        raise ValueError("key must be one typed PRNG key from jax.random.key / jax.random.split, "
                         f"got dtype {key.dtype}, shape {key.shape}")
    words = np.asarray(jax.random.key_data(key), dtype=np.uint32).ravel().tolist()
    return np.random.default_rng([*words, ALL_FAMILIES.index(family)])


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


def _rect(x0: float, y0: float, x1: float, y1: float) -> list[float]:
    return [min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)]


def _wall(along: str, at: float, lo: float, hi: float, t: float) -> list[float]:
    """A wall of thickness ``t`` centred on the line ``y = at`` (``along="x"``, a horizontal
    wall from x = lo to hi) or ``x = at`` (``along="y"``, vertical)."""
    if along == "x":
        return _rect(lo, at - t / 2, hi, at + t / 2)
    return _rect(at - t / 2, lo, at + t / 2, hi)


def _pieces(lo: float, hi: float, holes: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """``[lo, hi]`` minus the (disjoint) open ``holes``: the solid stretches of a wall."""
    out, cur = [], lo
    for a, b in sorted(holes):
        if a > cur:
            out.append((cur, a))
        cur = max(cur, b)
    if hi > cur:
        out.append((cur, hi))
    return out


def _no_traps() -> np.ndarray:
    return np.zeros((0, 5))


# ---------------------------------------------------------------------------------------------
# layouts
# ---------------------------------------------------------------------------------------------


def forest_layout(rng: np.random.Generator) -> Layout:
    """10-30 axis-aligned blocks, each side 2-12 % of the map side, anywhere in the map."""
    n = int(rng.integers(10, 31))
    wh = rng.uniform(0.02, 0.12, size=(n, 2))
    xy = rng.uniform(0.0, 1.0, size=(n, 2)) * (1.0 - wh)
    return Layout(np.concatenate([xy, xy + wh], axis=1), _no_traps())


def _overlaps(box: np.ndarray, boxes: list[np.ndarray], margin: float) -> bool:
    return any(
        box[0] < b[2] + margin and b[0] < box[2] + margin
        and box[1] < b[3] + margin and b[1] < box[3] + margin
        for b in boxes
    )  # fmt: skip


def bugtrap_layout(rng: np.random.Generator) -> Layout:
    """1-3 U-shaped traps plus 3-8 small clutter blocks.

    A trap is a box of 20-38 % of the side per axis with walls 2.5-4 % thick on three sides;
    the fourth (open) side is random. Traps keep ``MIN_PASSAGE`` from the border (a trap whose
    mouth faced a border it touched would seal its inside) and 1.5 ``MIN_PASSAGE`` from each
    other; clutter keeps ``MIN_PASSAGE`` from every trap (so it never plugs a mouth) and from
    other clutter, so the free space is one component.
    """
    n_traps = int(rng.integers(1, 4))
    m = MIN_PASSAGE
    boxes: list[np.ndarray] = []
    rects: list[list[float]] = []
    traps: list[list[float]] = []
    for _ in range(100 * n_traps):  # bounded rejection sampling keeps the layout a pure function
        if len(boxes) == n_traps:
            break
        w, h = rng.uniform(0.20, 0.38, size=2)
        x0 = rng.uniform(m, 1 - m - w)
        y0 = rng.uniform(m, 1 - m - h)
        t = float(rng.uniform(0.025, 0.04))
        side = int(rng.integers(0, 4))
        box = np.array([x0, y0, x0 + w, y0 + h])
        if _overlaps(box, boxes, 1.5 * m):
            continue
        boxes.append(box)
        traps.append([*box, side])
        x1, y1 = x0 + w, y0 + h
        walls = {
            0: _rect(x0, y0, x1, y0 + t),  # top
            1: _rect(x0, y1 - t, x1, y1),  # bottom
            2: _rect(x0, y0, x0 + t, y1),  # left
            3: _rect(x1 - t, y0, x1, y1),  # right
        }
        open_wall = {0: 2, 1: 3, 2: 0, 3: 1}[side]  # open side -> the wall left out
        rects += [r for k, r in walls.items() if k != open_wall]
    n_clutter = int(rng.integers(3, 9))
    clutter: list[np.ndarray] = []
    for _ in range(50 * n_clutter):
        if len(clutter) == n_clutter:
            break
        wh = rng.uniform(0.02, 0.06, size=2)
        xy = rng.uniform(0.0, 1.0, size=2) * (1.0 - wh)
        box = np.concatenate([xy, xy + wh])
        # apart from each other too: then no two obstacles touch, and none can close a pocket
        if _overlaps(box, boxes + clutter, m):
            continue
        clutter.append(box)
        rects.append(box.tolist())
    return Layout(np.array(rects, np.float64).reshape(-1, 4), np.array(traps).reshape(-1, 5))


def maze_layout(rng: np.random.Generator) -> Layout:
    """A perfect maze: randomised depth-first search over a coarse grid of 5..8 x 5..8 cells,
    walls of thickness 1/40 of the side on every coarse edge the search did not open (the map
    border closes the outside). Its free space is one tree-shaped component."""
    nr, nc = (int(v) for v in rng.integers(5, 9, size=2))
    t = 1.0 / 40.0
    visited = np.zeros((nr, nc), bool)
    opened: set[tuple[tuple[int, int], tuple[int, int]]] = set()
    start = (int(rng.integers(nr)), int(rng.integers(nc)))
    stack = [start]
    visited[start] = True
    while stack:
        r, c = stack[-1]
        nbrs = [
            (r + dr, c + dc)
            for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if 0 <= r + dr < nr and 0 <= c + dc < nc and not visited[r + dr, c + dc]
        ]
        if not nbrs:
            stack.pop()
            continue
        nxt = nbrs[int(rng.integers(len(nbrs)))]
        opened.add(tuple(sorted(((r, c), nxt))))
        visited[nxt] = True
        stack.append(nxt)
    rects = []
    for r in range(nr):
        for c in range(nc):
            # wall below (r, c): the horizontal line y = (r + 1) / nr over column c
            if r + 1 < nr and ((r, c), (r + 1, c)) not in opened:
                rects.append(_wall("x", (r + 1) / nr, c / nc - t / 2, (c + 1) / nc + t / 2, t))
            if c + 1 < nc and ((r, c), (r, c + 1)) not in opened:
                rects.append(_wall("y", (c + 1) / nc, r / nr - t / 2, (r + 1) / nr + t / 2, t))
    return Layout(np.array(rects, np.float64).reshape(-1, 4), _no_traps())


def gaps_layout(rng: np.random.Generator) -> Layout:
    """1-3 parallel walls across the whole map, each with 1-2 gaps.

    Walls are evenly spaced (jittered by up to 4 % of the side), 4-8 % thick, all horizontal or
    all vertical. Gaps are 6-15 % wide. The first gap of wall i either alternates (near one end
    of the wall for even i, near the other for odd i) or shifts by a steady step from wall to
    wall; a second gap (half the walls) lies anywhere at least ``MIN_PASSAGE`` from the first.
    """
    k = int(rng.integers(1, 4))
    along = "x" if rng.random() < 0.5 else "y"  # "x": horizontal walls
    t = float(rng.uniform(0.04, 0.08))
    pos = (np.arange(k) + 1) / (k + 1) + rng.uniform(-0.04, 0.04, size=k)
    alternating = rng.random() < 0.5
    near = rng.uniform(0.08, 0.3)
    shift0 = rng.uniform(0.1, 0.9)
    step = rng.uniform(0.15, 0.3) * (1 if rng.random() < 0.5 else -1)
    rects = []
    for i in range(k):
        w = float(rng.uniform(0.06, 0.15))
        if alternating:
            centre = near if i % 2 == 0 else 1.0 - near
        else:
            centre = shift0 + i * step
            centre = 0.9 - abs((centre - 0.1) % 1.6 - 0.8)  # reflect into [0.1, 0.9]
        centre = float(np.clip(centre, w / 2, 1 - w / 2))
        holes = [(centre - w / 2, centre + w / 2)]
        if rng.random() < 0.5:
            w2 = float(rng.uniform(0.06, 0.15))
            for _ in range(20):
                c2 = float(rng.uniform(w2 / 2, 1 - w2 / 2))
                if abs(c2 - centre) >= (w + w2) / 2 + MIN_PASSAGE:
                    holes.append((c2 - w2 / 2, c2 + w2 / 2))
                    break
        for a, b in _pieces(0.0, 1.0, holes):
            rects.append(_wall(along, float(pos[i]), a, b, t))
    return Layout(np.array(rects, np.float64).reshape(-1, 4), _no_traps())


def rooms_layout(rng: np.random.Generator) -> Layout:
    """A 2..3 x 2..3 grid of rooms. Inner wall lines sit at even spacing jittered by up to 5 %
    of the side, 2.5-4 % thick; each stretch of wall between two rooms has one door 6-12 % wide,
    at least 4 % clear of the walls that cross it, so every room reaches every other."""
    nr, nc = (int(v) for v in rng.integers(2, 4, size=2))
    t = float(rng.uniform(0.025, 0.04))
    ys = np.concatenate([[0.0], np.arange(1, nr) / nr + rng.uniform(-0.05, 0.05, nr - 1), [1.0]])
    xs = np.concatenate([[0.0], np.arange(1, nc) / nc + rng.uniform(-0.05, 0.05, nc - 1), [1.0]])
    rects = []

    def wall_with_door(along: str, at: float, lo: float, hi: float) -> None:
        # the stretch between the crossing walls (or the border) that bound it
        a = lo + (t / 2 if lo > 0 else 0.0)
        b = hi - (t / 2 if hi < 1 else 0.0)
        w = float(rng.uniform(0.06, 0.12))
        # keep a stub of wall at both ends: a door flush with a corner reads as a missing wall
        lo_d, hi_d = a + 0.04, b - 0.04 - w
        d0 = float(rng.uniform(lo_d, hi_d)) if hi_d > lo_d else 0.5 * (a + b - w)
        for p, q in _pieces(lo, hi, [(d0, d0 + w)]):
            rects.append(_wall(along, at, p, q, t))

    for i in range(1, nr):  # horizontal lines, one stretch per room column
        for j in range(nc):
            wall_with_door("x", float(ys[i]), float(xs[j]), float(xs[j + 1]))
    for j in range(1, nc):  # vertical lines, one stretch per room row
        for i in range(nr):
            wall_with_door("y", float(xs[j]), float(ys[i]), float(ys[i + 1]))
    return Layout(np.array(rects, np.float64).reshape(-1, 4), _no_traps())


# ---------------------------------------------------------------------------------------------
# the fixed family: hand-made maps on a design grid
# ---------------------------------------------------------------------------------------------

FIXED_MAPS = ("wall_gap", "bug_trap", "narrow_passage", "forest_20", "two_walls", "forest_30",
              "open", "forest_10")  # the benchmark's order: its problem b uses map b % 8
FIXED_DESIGN_SIZE = 64

# obstacle rectangles (c0, r0, c1, r1) in design cells, half-open
_FIXED_CELLS = {
    "wall_gap": [(30, 0, 34, 8), (30, 14, 34, 64)],
    "bug_trap": [(16, 16, 40, 18), (16, 46, 40, 48), (38, 16, 40, 48),  # top, bottom, back
                 (16, 16, 18, 24), (16, 40, 18, 48)],  # the lips either side of the mouth
    "narrow_passage": [(29, 0, 35, 38), (29, 40, 35, 64)],
    "two_walls": [(21, 0, 24, 48), (42, 16, 45, 64)],
    "open": [],
}
_FIXED_FORESTS = {"forest_20": (0.20, 1), "forest_30": (0.30, 2), "forest_10": (0.10, 3)}
_FIXED_TRAPS = {"bug_trap": [(16, 16, 40, 48, 0)]}  # bounding box, open side 0 = left
_FIXED_REGIONS = {"bug_trap": ((20, 20, 36, 44), (56, 0, 64, 64))}  # start, goal


def _design(cells) -> np.ndarray:
    """Rectangles in design cells as fractions of the side: float64 ``[K, 4]``."""
    return np.array(cells, np.float64).reshape(-1, 4) / FIXED_DESIGN_SIZE


def _forest_cells(density: float, seed: int) -> list[tuple[int, int, int, int]]:
    """Blocks of 2..8 design cells a side, placed by ``seed``, until ``density`` of the design
    grid is blocked (the draws are the benchmark's old generator's, so its maps keep their
    bytes)."""
    n = FIXED_DESIGN_SIZE
    rng = np.random.default_rng(seed)
    occ = np.zeros((n, n), bool)
    out = []
    while occ.mean() < density:
        h, w = rng.integers(2, 9, size=2)
        r, c = rng.integers(0, n - h + 1), rng.integers(0, n - w + 1)
        occ[r : r + h, c : c + w] = True
        out.append((int(c), int(r), int(c + w), int(r + h)))
    return out


@functools.cache
def fixed_layout(name: str) -> Layout:
    """The layout of the fixed map ``name`` (one of ``FIXED_MAPS``)."""
    if name not in FIXED_MAPS:
        raise ValueError(f"unknown fixed map {name!r}; the fixed maps are {FIXED_MAPS}")
    cells = _FIXED_CELLS[name] if name in _FIXED_CELLS else _forest_cells(*_FIXED_FORESTS[name])
    traps = np.array(_FIXED_TRAPS.get(name, []), np.float64).reshape(-1, 5)
    traps[:, :4] /= FIXED_DESIGN_SIZE
    lay = Layout(_design(cells), traps)
    lay.rects_Kx4.flags.writeable = lay.traps_Tx5.flags.writeable = False  # shared by the cache
    return lay


def fixed_family_layout(rng: np.random.Generator) -> Layout:
    """One of the fixed maps, picked by ``rng``: the family as a distribution, for code that
    draws maps by key."""
    return fixed_layout(FIXED_MAPS[int(rng.integers(len(FIXED_MAPS)))])


def fixed_maps(H: int = FIXED_DESIGN_SIZE, W: int | None = None) -> list[tuple[str, np.ndarray]]:
    """Every fixed map as ``(name, occ bool [H, W])``, in ``FIXED_MAPS`` order."""
    return [(name, rasterise(fixed_layout(name), H, W)) for name in FIXED_MAPS]


def fixed_regions(name: str, H: int, W: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Where problems on the fixed map ``name`` start and end: free cells, bool ``[H, W]`` each.
    Every free cell, except on the bug trap: inside its cup, and the right eighth of the map."""
    free = ~rasterise(fixed_layout(name), H, W)
    if name not in _FIXED_REGIONS:
        return free, free.copy()
    start, goal = (rasterise(Layout(_design(r), _no_traps()), H, W) & free
                   for r in _FIXED_REGIONS[name])
    return start, goal


_LAYOUTS = {
    "forest": forest_layout,
    "bugtrap": bugtrap_layout,
    "maze": maze_layout,
    "gaps": gaps_layout,
    "rooms": rooms_layout,
    "fixed": fixed_family_layout,
}


# ---------------------------------------------------------------------------------------------
# public entry points
# ---------------------------------------------------------------------------------------------


def _family(family: str) -> str:
    if family not in _LAYOUTS:
        raise ValueError(f"unknown map family {family!r}; the families are {ALL_FAMILIES}")
    return family


def layout(family: str, key: jax.Array) -> Layout:
    """The resolution-free layout that ``generate(family, key, ...)`` rasterises."""
    return _LAYOUTS[_family(family)](_rng(key, family))


def generate(family: str, key: jax.Array, H: int, W: int | None = None) -> np.ndarray:
    """One map of ``family`` drawn from the typed PRNG ``key``: bool ``[H, W]`` (``W = H`` if
    not given), True = obstacle. Same key, same bytes; the layout does not depend on the size."""
    return rasterise(layout(family, key), H, W)


def generate_batch(
    family: str, key: jax.Array, n: int, H: int, W: int | None = None
) -> np.ndarray:
    """``n`` maps of ``family`` from ``jax.random.split(key, n)``: bool ``[n, H, W]``."""
    W = H if W is None else W
    keys = jax.random.split(key, n)
    out = np.zeros((n, H, W), bool)
    for i in range(n):
        out[i] = generate(family, keys[i], H, W)
    return out


def forest(key: jax.Array, H: int, W: int | None = None) -> np.ndarray:
    """Scattered blocks of random size: bool ``[H, W]``."""
    return generate("forest", key, H, W)


def bugtrap(key: jax.Array, H: int, W: int | None = None) -> np.ndarray:
    """1-3 U-shaped traps with clutter: bool ``[H, W]``."""
    return generate("bugtrap", key, H, W)


def maze(key: jax.Array, H: int, W: int | None = None) -> np.ndarray:
    """A perfect corridor maze: bool ``[H, W]``."""
    return generate("maze", key, H, W)


def gaps(key: jax.Array, H: int, W: int | None = None) -> np.ndarray:
    """Walls across the map with narrow (alternating or shifting) gaps: bool ``[H, W]``."""
    return generate("gaps", key, H, W)


def rooms(key: jax.Array, H: int, W: int | None = None) -> np.ndarray:
    """Rooms joined by doors: bool ``[H, W]``."""
    return generate("rooms", key, H, W)


def fixed(key: jax.Array, H: int, W: int | None = None) -> np.ndarray:
    """One of the hand-made fixed maps, picked by ``key``: bool ``[H, W]``."""
    return generate("fixed", key, H, W)
