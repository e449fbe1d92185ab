"""The planner's collision check in jnp: is a segment (or a point) free on a grid?

Vectorised and jittable: a segment is tested against the cells of a fixed window around it,
so its cost does not depend on the map's size. Every obstacle cell is widened by
``SEGMENT_TOL`` cells so float32 rounding can only make the check more cautious, never call a
colliding segment free; ``geometry.exact`` is the float64 checker it is tested against.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

SEGMENT_TOL = 1e-5  # cells; float32 rounding on coordinates < 4096 stays well below this
LENGTH_SLACK = 1e-3  # cells a segment may exceed max_len by (rounding), if the window holds it


def window_size(max_len: float) -> int:
    """Cells per axis that a segment of length <= max_len can touch.

    The 1e-4 covers the checker's length slack, the SEGMENT_TOL widening on both sides and the
    float32 length rounding, so a max_len just below an integer still gets the extra cell.
    """
    return int(math.ceil(max_len + 1e-4)) + 1


def segment_free(occ_HxW: jax.Array, p0_2: jax.Array, p1_2: jax.Array, max_len: float) -> jax.Array:
    """True when the segment p0-p1 misses the interior of every obstacle cell.

    Exact separating-axis test against every cell of the segment's bounding window (a static
    ``w x w`` window, ``w = window_size(max_len)``). Segments longer than ``max_len`` (beyond
    float32 rounding) or touching more cells than the window holds are reported as colliding
    (conservative).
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
    # The window is what limits the check, so test it directly: a length test alone needs a
    # slack that grows with the coordinates (a full step at x ~ 100 rounds to 3 + 1e-5 in
    # float32), and a slack too tight rejected good extensions far from the origin.
    c1 = jnp.floor(hi[0] + SEGMENT_TOL).astype(jnp.int32)
    r1 = jnp.floor(hi[1] + SEGMENT_TOL).astype(jnp.int32)
    too_long = (length > max_len + LENGTH_SLACK) | (c1 - c0 >= w) | (r1 - r0 >= w)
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

