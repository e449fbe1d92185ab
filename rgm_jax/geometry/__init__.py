"""Grid geometry, in three parts: ``collision`` (the planner's jnp segment check, on its hot
path), ``exact`` (the float64 checker it is tested against) and ``optima`` (distance fields,
exact optimal paths, the lattice path, the near-optimal corridor), and ``resample`` (a map at a
coarser grid, its walls and gaps kept).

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

from rgm_jax.geometry.collision import (
    SEGMENT_TOL,
    point_free,
    segment_free,
    segments_free,
    window_size,
)
from rgm_jax.geometry.exact import convex_corners, segment_free_np, segments_free_np
from rgm_jax.geometry.optima import corridor, distance_field, lattice_path, optimal_cost
from rgm_jax.geometry.resample import coarse_occupancy

__all__ = [
    "SEGMENT_TOL",
    "coarse_occupancy",
    "convex_corners",
    "corridor",
    "distance_field",
    "lattice_path",
    "optimal_cost",
    "point_free",
    "segment_free",
    "segment_free_np",
    "segments_free",
    "segments_free_np",
    "window_size",
]
