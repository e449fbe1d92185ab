"""Sampling distributions: uniform over the map, a heuristic mask, and the informed ellipse.

Each takes uniforms in [0, 1) drawn beforehand rather than a key: the planner draws a whole
record chunk's randomness in one call, because a threefry call per iteration was ~30 % of an
RRT* iteration on a CPU.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def uniform(u_2: jax.Array, H: int, W: int) -> jax.Array:
    """A uniform point in [0, W) x [0, H): ``[2]``, from two uniforms."""
    return u_2 * jnp.array([W, H], jnp.float32)


HEURISTIC_MODES = ("proportional", "free", "threshold")


def heuristic_weights(heuristic_HxW: jax.Array, occ_HxW: jax.Array, mode: str,
                      threshold: float) -> jax.Array:
    """The mass ``from_cdf`` samples cells by, from a heuristic in [0, 1]:

    - ``proportional``: h itself (the paper): the faint background over thousands of cells,
      obstacles included, draws part of the heuristic's samples;
    - ``free``: h on free cells only;
    - ``threshold``: uniform over the free cells with h > ``threshold``.
    """
    h = jnp.maximum(heuristic_HxW.astype(jnp.float32), 0.0)
    if mode == "proportional":
        return h
    free = ~occ_HxW.astype(bool)
    if mode == "free":
        return jnp.where(free, h, 0.0)
    if mode == "threshold":
        return (free & (h > threshold)).astype(jnp.float32)
    raise ValueError(f"heuristic mode {mode!r}: expected one of {HEURISTIC_MODES}")


def heuristic_cdf(heuristic_HxW: jax.Array) -> jax.Array:
    """Flat cumulative mass of a non-negative mask, ``[H * W]``; sampled by ``from_cdf``."""
    return jnp.cumsum(jnp.maximum(heuristic_HxW, 0.0).reshape(-1).astype(jnp.float32))


def from_cdf(u_3: jax.Array, cdf_M: jax.Array, H: int, W: int) -> jax.Array:
    """A cell with probability proportional to its mass, then a uniform point inside it."""
    u = u_3[0] * cdf_M[-1]
    # side="right" never picks a zero-mass cell: u lies strictly past its cumulative value.
    cell = jnp.clip(jnp.searchsorted(cdf_M, u, side="right"), 0, H * W - 1)
    r, c = cell // W, cell % W
    return jnp.stack([c, r]).astype(jnp.float32) + u_3[1:]


def in_ellipse(x_2: jax.Array, start_2: jax.Array, goal_2: jax.Array, c_best: jax.Array):
    """Inside the informed set ``|x - start| + |x - goal| <= c_best``."""
    return jnp.linalg.norm(x_2 - start_2) + jnp.linalg.norm(x_2 - goal_2) <= c_best


def informed(u_base_2: jax.Array, u_2T: jax.Array, start_2, goal_2, c_best, H: int, W: int
             ) -> jax.Array:
    """Uniform in the ellipse with foci start, goal and major axis c_best, clipped to the map.

    ``T = len(u_2T) // 2`` draws are made at once and the first inside the map is kept
    (Gammell et al. 2014 sample the ellipse directly; rejection only handles its part off the
    map). With no finite ``c_best`` yet the sample is uniform over the map, from ``u_base_2``:
    the uniforms plain RRT* draws, so both grow the same tree until the first path.
    """
    tries = u_2T.shape[0] // 2
    c_min = jnp.linalg.norm(goal_2 - start_2)
    finite = jnp.isfinite(c_best)
    cb = jnp.where(finite, jnp.maximum(c_best, c_min), c_min + 1.0)
    a = cb / 2
    b = jnp.sqrt(jnp.maximum(cb * cb - c_min * c_min, 0.0)) / 2
    d = (goal_2 - start_2) / jnp.maximum(c_min, 1e-9)
    rad = jnp.sqrt(u_2T[:tries])
    phi = u_2T[tries:] * (2 * jnp.pi)
    u, v = a * rad * jnp.cos(phi), b * rad * jnp.sin(phi)
    centre = (start_2 + goal_2) / 2
    pts = centre[None, :] + u[:, None] * d[None, :] + v[:, None] * jnp.stack([-d[1], d[0]])[None]
    on_map = (pts[:, 0] >= 0) & (pts[:, 0] < W) & (pts[:, 1] >= 0) & (pts[:, 1] < H)
    pick = pts[jnp.argmax(on_map)]
    return jnp.where(finite, pick, uniform(u_base_2, H, W))
