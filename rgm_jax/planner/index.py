"""A bucket grid over the tree's nodes: nearest-node, near-set and goal queries that look at
the nodes around the query point instead of the whole buffer, and stay exact.

The map is cut into square buckets of side ``s`` just above the longest segment the planner
checks, so every near ball (radius <= step) and the goal ball (goal_radius) lies inside the 3 x 3
buckets around its centre. Each bucket keeps up to ``C`` node indices in insertion order (so
in index order) with their positions, in one ``[Gh + 4, Gw + 4, 3, C]`` buffer whose border of
empty buckets lets a 3 x 3 (or 5 x 5) block be one static ``dynamic_slice`` anywhere (ids
ride along as float32, exact below 2^24, so a query and an insertion are one gather or
scatter each).

Exactness: a query answers from its block when the block provably holds the answer, and
otherwise falls back to the whole buffer (``rowwise``, so only the problems that need it pay):

- nearest: the block's best node is the nearest when it is closer than the block's edge;
  otherwise the used slots are scanned (empty neighbourhoods: early sparse trees, samples in
  unexplored space or deep in obstacles);
- near set: every node of the ball is in the block; the set is the first ``K`` node indices
  of the ball as before, so a ball holding more than ``K`` falls back to the ordered scan;
- a bucket that received more than ``C`` nodes (crowded by a heuristic) is incomplete, and any
  query touching it falls back.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from rgm_jax.planner.config import PlannerConfig

INF = jnp.float32(jnp.inf)
PAD = 2  # empty buckets around the map: room for a 5 x 5 block at its edge


@struct.dataclass
class Grid:
    pts: jax.Array  # [Gh + 4, Gw + 4, 3, C] f32: x, y (inf: empty) and node id (N: empty) of
    #                 the bucket's nodes in insertion order
    count: jax.Array  # [Gh + 4, Gw + 4] i32, nodes that fell in the bucket (> C: overflowed)


def cell_size(cfg: PlannerConfig) -> float:
    # Just above the longest query radius, so a ball touching a bucket's edge exactly still
    # lies inside the 3 x 3 block despite float rounding.
    return cfg.max_segment * (1 + 1e-4)


def dims(H: int, W: int, cfg: PlannerConfig) -> tuple[int, int, int]:
    """Buckets down, buckets across, and nodes a bucket holds (``C``)."""
    s = cell_size(cfg)
    Gh, Gw = math.ceil(H / s), math.ceil(W / s)
    if cfg.bucket_cap is not None:
        C = cfg.bucket_cap
    else:
        # A few times the mean occupancy of a full buffer spread over the whole map, rounded
        # up to a multiple of 8; crowded buckets overflow and their queries fall back.
        full = min(cfg.max_nodes, cfg.iterations + 1)  # the most nodes a run can insert
        C = 8 * math.ceil(cfg.bucket_spread * full / (Gh * Gw) / 8)
    return Gh, Gw, max(1, min(C, cfg.max_nodes))


def _bucket(p_2: jax.Array, s: float, Gh: int, Gw: int) -> tuple[jax.Array, jax.Array]:
    """Padded (row, column) of the bucket holding point (x, y)."""
    i = jnp.clip(jnp.floor(p_2[1] / s).astype(jnp.int32), 0, Gh - 1) + PAD
    j = jnp.clip(jnp.floor(p_2[0] / s).astype(jnp.int32), 0, Gw - 1) + PAD
    return i, j


def empty_grid(root_2: jax.Array, H: int, W: int, cfg: PlannerConfig) -> Grid:
    Gh, Gw, C = dims(H, W, cfg)
    if cfg.max_nodes >= 2**24:
        raise ValueError(f"PlannerConfig.max_nodes={cfg.max_nodes}: the grid index holds node ids "
                         "as float32, exact below 2^24; use index='scan'")
    empty = jnp.array([jnp.inf, jnp.inf, cfg.max_nodes], jnp.float32)[:, None]
    g = Grid(pts=jnp.broadcast_to(empty, (Gh + 2 * PAD, Gw + 2 * PAD, 3, C)),
             count=jnp.zeros((Gh + 2 * PAD, Gw + 2 * PAD), jnp.int32))
    return insert(g, jnp.array(True), jnp.array(0, jnp.int32), root_2.astype(jnp.float32), H, W,
                  cfg)


def insert(g: Grid, ok: jax.Array, node: jax.Array, p_2: jax.Array, H: int, W: int,
           cfg: PlannerConfig) -> Grid:
    """Add ``node`` at ``p_2`` when ``ok``; a full bucket only counts it (it overflows)."""
    Gh, Gw, C = dims(H, W, cfg)
    i, j = _bucket(p_2, cell_size(cfg), Gh, Gw)
    c = g.count[i, j]
    k = jnp.where(ok & (c < C), c, C)  # C is out of bounds: the scatter drops it
    v = jnp.stack([p_2[0], p_2[1], node.astype(jnp.float32)])
    return Grid(pts=g.pts.at[i, j, :, k].set(v, mode="drop"),
                count=g.count.at[i, j].add(ok.astype(jnp.int32)))


def block(g: Grid, p_2: jax.Array, H: int, W: int, cfg: PlannerConfig, reach: int = 1):
    """The ``(2 reach + 1)^2`` buckets around ``p_2``: node ids, x, y ``[M]``, whether any of
    them overflowed, and the distance from ``p_2`` within which every node is in the block."""
    Gh, Gw, C = dims(H, W, cfg)
    s = cell_size(cfg)
    i, j = _bucket(p_2, s, Gh, Gw)
    w = 2 * reach + 1
    b = jax.lax.dynamic_slice(g.pts, (i - reach, j - reach, 0, 0), (w, w, 3, C))
    b = jnp.moveaxis(b, 2, 0).reshape(3, w * w * C)
    over = jnp.any(jax.lax.dynamic_slice(g.count, (i - reach, j - reach), (w, w)) > C)
    # Unpadded bucket rows iu - reach .. iu + reach; a side that reaches the map's edge holds
    # everything beyond it.
    iu, ju = i - PAD, j - PAD
    lo_y = jnp.where(iu - reach <= 0, INF, p_2[1] - (iu - reach) * s)
    hi_y = jnp.where(iu + reach >= Gh - 1, INF, (iu + reach + 1) * s - p_2[1])
    lo_x = jnp.where(ju - reach <= 0, INF, p_2[0] - (ju - reach) * s)
    hi_x = jnp.where(ju + reach >= Gw - 1, INF, (ju + reach + 1) * s - p_2[0])
    margin = jnp.minimum(jnp.minimum(lo_y, hi_y), jnp.minimum(lo_x, hi_x))
    return b[2].astype(jnp.int32), b[0], b[1], over, margin


def count_upto(mask_N: jax.Array) -> jax.Array:
    """Inclusive running count of a bool mask, ``[N]`` int32.

    Two small matmuls over blocks of 32 instead of ``jnp.cumsum``: XLA:CPU lowers cumsum to a
    padded reduce-window, far slower here (docs/planner.md has the measurement).
    Exact: float32 holds integers up to 2^24.
    """
    N = mask_N.shape[0]
    blk = 32
    nb = -(-N // blk)
    x = jnp.pad(mask_N.astype(jnp.float32), (0, nb * blk - N)).reshape(nb, blk)
    inner = x @ jnp.triu(jnp.ones((blk, blk), jnp.float32))  # within-block inclusive
    before = inner[:, -1] @ jnp.triu(jnp.ones((nb, nb), jnp.float32), 1)  # earlier blocks
    return (inner + before[:, None]).reshape(-1)[:N].astype(jnp.int32)

