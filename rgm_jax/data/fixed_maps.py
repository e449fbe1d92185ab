"""The fixed family: eight hand-made maps on a 64-cell design grid (the planner benchmark's),
beside the random families of ``maps.py``; rasterised at any size like them."""

from __future__ import annotations

import functools

import numpy as np

from rgm_jax.data.layout import Layout, no_traps, rasterise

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
    start, goal = (rasterise(Layout(_design(r), no_traps()), H, W) & free
                   for r in _FIXED_REGIONS[name])
    return start, goal

