"""How a map and a problem are encoded on their way into the model: the ground floor every stage
imports (the dataset build, training, inference and the evaluation all encode the same way).

``model_maps``: a map at the model's size, its walls and gaps kept. ``model_points``: start and
goal in the model's cells. ``state_images``: start and goal as disks. ``to_model_res``: a mask
or map resampled to the model's grid. ``layout_hash``: a map's identity.
"""

from __future__ import annotations

import hashlib

import jax
import jax.numpy as jnp
import numpy as np

from rgm_jax import geometry


def layout_hash(occ) -> str:
    """A map's identity: the sha256 of its occupancy grid (shape and cells)."""
    occ = np.asarray(occ, bool)
    return hashlib.sha256(str(occ.shape).encode() + np.packbits(occ).tobytes()).hexdigest()


def to_model_res(x_PxHxW: np.ndarray, size: int, mode: str = "area") -> np.ndarray:
    """Masks or maps ``[P, H, W]`` at ``[P, size, size]``, float32 in [0, 1] (H, W >= size).

    "area": antialiased (area-weighted) resampling. "max": each model cell takes the largest
    value of the fine cells whose centres it contains (the fine cells partition the model
    cells, so every fine cell that is set sets exactly one model cell)."""
    x = np.asarray(x_PxHxW, np.float32)
    if mode not in ("area", "max"):
        raise ValueError(f"to_model_res mode={mode!r}: 'area' or 'max'")
    if x.shape[1:] == (size, size):
        return x
    if mode == "max":
        if min(x.shape[1:]) < size:
            raise ValueError(f"to_model_res: max-pooling needs a grid at least {size} cells a "
                             f"side, got {x.shape[1:]}")
        firsts = [np.searchsorted((np.arange(n) + 0.5) * size / n, np.arange(size))
                  for n in x.shape[1:]]
        return np.maximum.reduceat(np.maximum.reduceat(x, firsts[0], axis=1), firsts[1], axis=2)
    y = jax.image.resize(jnp.asarray(x), (x.shape[0], size, size), "linear", antialias=True)
    return np.clip(np.asarray(y), 0.0, 1.0)


def model_maps(occ_BxHxW, size: int) -> np.ndarray:
    """Maps ``[B, H, W]`` (True = obstacle) at the model's ``size``: bool ``[B, size, size]``.
    A finer map is coarsened with its walls and gaps kept (``geometry.coarse_occupancy``: a
    one-cell wall at 201 stays a wall at 64, a one-cell gap stays open); a coarser one is
    area-resampled, an obstacle where it is above one half."""
    occ = np.asarray(occ_BxHxW, bool)
    if occ.shape[1:] == (size, size):
        return occ
    if min(occ.shape[1:]) >= size:
        return np.stack([geometry.coarse_occupancy(o, size)[0] for o in occ])
    return to_model_res(occ, size) > 0.5


def model_points(p_Bx2, shape_HW: tuple[int, int], size: int) -> np.ndarray:
    """Points ``(x, y)`` on a map of ``shape_HW`` in the cells of the model's ``size x size``
    input, which the map is resampled to (stretched, where it is not square)."""
    H, W = shape_HW
    return np.asarray(p_Bx2, np.float64) * np.array([size / W, size / H])


def state_images(start_Bx2, goal_Bx2, size: int, radius: float) -> np.ndarray:
    """Start and goal as disks of ``radius`` cells: float32 ``[B, size, size, 2]``."""
    c = np.arange(size, dtype=np.float32) + 0.5  # cell centres
    out = []
    for p in (np.asarray(start_Bx2, np.float32), np.asarray(goal_Bx2, np.float32)):
        d2 = (c[None, None, :] - p[:, 0, None, None]) ** 2 + (
            c[None, :, None] - p[:, 1, None, None]
        ) ** 2
        out.append((d2 <= radius * radius).astype(np.float32))
    return np.stack(out, axis=-1)
