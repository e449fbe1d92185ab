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

import jax
import jax.numpy as jnp
import numpy as np

from rgm_jax.data.fixed_maps import FIXED_MAPS as FIXED_MAPS
from rgm_jax.data.fixed_maps import fixed_family_layout
from rgm_jax.data.fixed_maps import fixed_layout as fixed_layout
from rgm_jax.data.fixed_maps import fixed_maps as fixed_maps
from rgm_jax.data.fixed_maps import fixed_regions as fixed_regions
from rgm_jax.data.layout import Layout, no_traps, pieces, rasterise, rect, wall
from rgm_jax.data.layout import trap_interior as trap_interior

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


# ---------------------------------------------------------------------------------------------
# layouts
# ---------------------------------------------------------------------------------------------


def forest_layout(rng: np.random.Generator) -> Layout:
    """10-30 axis-aligned blocks, each side 2-12 % of the map side, anywhere in the map."""
    n = int(rng.integers(10, 31))
    wh = rng.uniform(0.02, 0.12, size=(n, 2))
    xy = rng.uniform(0.0, 1.0, size=(n, 2)) * (1.0 - wh)
    return Layout(np.concatenate([xy, xy + wh], axis=1), no_traps())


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
            0: rect(x0, y0, x1, y0 + t),  # top
            1: rect(x0, y1 - t, x1, y1),  # bottom
            2: rect(x0, y0, x0 + t, y1),  # left
            3: rect(x1 - t, y0, x1, y1),  # right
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
                rects.append(wall("x", (r + 1) / nr, c / nc - t / 2, (c + 1) / nc + t / 2, t))
            if c + 1 < nc and ((r, c), (r, c + 1)) not in opened:
                rects.append(wall("y", (c + 1) / nc, r / nr - t / 2, (r + 1) / nr + t / 2, t))
    return Layout(np.array(rects, np.float64).reshape(-1, 4), no_traps())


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
        for a, b in pieces(0.0, 1.0, holes):
            rects.append(wall(along, float(pos[i]), a, b, t))
    return Layout(np.array(rects, np.float64).reshape(-1, 4), no_traps())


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
        for p, q in pieces(lo, hi, [(d0, d0 + w)]):
            rects.append(wall(along, at, p, q, t))

    for i in range(1, nr):  # horizontal lines, one stretch per room column
        for j in range(nc):
            wall_with_door("x", float(ys[i]), float(xs[j]), float(xs[j + 1]))
    for j in range(1, nc):  # vertical lines, one stretch per room row
        for i in range(nr):
            wall_with_door("y", float(xs[j]), float(ys[i]), float(ys[i + 1]))
    return Layout(np.array(rects, np.float64).reshape(-1, 4), no_traps())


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
