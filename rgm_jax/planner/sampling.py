"""Sampling distributions: uniform over the map, a heuristic mask, and the informed ellipse."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def uniform(key: jax.Array, H: int, W: int) -> jax.Array:
    """A uniform point in [0, W) x [0, H): ``[2]``."""
    return jax.random.uniform(key, (2,)) * jnp.array([W, H], jnp.float32)


def heuristic_cdf(heuristic_HxW: jax.Array) -> jax.Array:
    """Flat cumulative mass of a non-negative mask, ``[H * W]``; sampled by ``from_cdf``."""
    return jnp.cumsum(jnp.maximum(heuristic_HxW, 0.0).reshape(-1).astype(jnp.float32))


def from_cdf(key: jax.Array, cdf_M: jax.Array, H: int, W: int) -> jax.Array:
    """A cell with probability proportional to its mass, then a uniform point inside it."""
    k_cell, k_in = jax.random.split(key)
    u = jax.random.uniform(k_cell) * cdf_M[-1]
    # side="right" never picks a zero-mass cell: u lies strictly past its cumulative value.
    cell = jnp.clip(jnp.searchsorted(cdf_M, u, side="right"), 0, H * W - 1)
    r, c = cell // W, cell % W
    return jnp.stack([c, r]).astype(jnp.float32) + jax.random.uniform(k_in, (2,))


def in_ellipse(x_2: jax.Array, start_2: jax.Array, goal_2: jax.Array, c_best: jax.Array):
    """Inside the informed set ``|x - start| + |x - goal| <= c_best``."""
    return jnp.linalg.norm(x_2 - start_2) + jnp.linalg.norm(x_2 - goal_2) <= c_best


def informed(
    key: jax.Array, start_2, goal_2, c_best, H: int, W: int, tries: int
) -> jax.Array:
    """Uniform in the ellipse with foci start, goal and major axis c_best, clipped to the map.

    ``tries`` draws are made at once and the first inside the map is kept (Gammell et al. 2014
    sample the ellipse directly; rejection only handles its part off the map). With no finite
    ``c_best`` yet the sample is uniform over the map.
    """
    k_u, k_e = jax.random.split(key)
    c_min = jnp.linalg.norm(goal_2 - start_2)
    finite = jnp.isfinite(c_best)
    cb = jnp.where(finite, jnp.maximum(c_best, c_min), c_min + 1.0)
    a = cb / 2
    b = jnp.sqrt(jnp.maximum(cb * cb - c_min * c_min, 0.0)) / 2
    d = (goal_2 - start_2) / jnp.maximum(c_min, 1e-9)
    k_r, k_phi = jax.random.split(k_e)
    rad = jnp.sqrt(jax.random.uniform(k_r, (tries,)))
    phi = jax.random.uniform(k_phi, (tries,)) * (2 * jnp.pi)
    u, v = a * rad * jnp.cos(phi), b * rad * jnp.sin(phi)
    centre = (start_2 + goal_2) / 2
    pts = centre[None, :] + u[:, None] * d[None, :] + v[:, None] * jnp.stack([-d[1], d[0]])[None]
    on_map = (pts[:, 0] >= 0) & (pts[:, 0] < W) & (pts[:, 1] >= 0) & (pts[:, 1] < H)
    pick = pts[jnp.argmax(on_map)]
    return jnp.where(finite, pick, uniform(k_u, H, W))
