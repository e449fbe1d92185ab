"""Training batches from a loaded split: shuffled, fixed-shape, resumable, optionally under the
eight symmetries of the square."""

from __future__ import annotations

import jax
import numpy as np

from rgm_jax.encodings import state_images


def symmetry(x_BxSxSxC: np.ndarray, k_B: np.ndarray) -> np.ndarray:
    """Sample b of ``x`` under symmetry ``k_B[b]`` of the square (0..7): ``k % 4`` quarter
    turns (``np.rot90`` over rows and columns), then a left-right flip when ``k >= 4``. In
    continuous (x, y) coordinates of an s-cell side, a quarter turn maps (x, y) to (y, s - x)
    and the flip maps (x, y) to (s - x, y). Exact: cells are only moved."""
    out = np.empty_like(x_BxSxSxC)
    for k in np.unique(k_B):
        sel = k_B == k
        y = np.rot90(x_BxSxSxC[sel], int(k) % 4, axes=(1, 2))
        out[sel] = y[:, :, ::-1] if k >= 4 else y
    return out


def batches(data: dict, key: jax.Array, batch_size: int, *, disk_radius: float = 2.0,
            start: int = 0, augment: bool = False):
    """Endless shuffled batches (a new permutation each epoch, from ``key``), each a dict of
    float32 in [0, 1]: ``map [B, s, s, 1]``, ``state [B, s, s, 2]``, ``heuristic [B, s, s, 1]``.
    The last partial batch of an epoch is dropped so every batch has the same shape. Batch i
    depends only on (data, key, batch_size, i): ``start=n`` yields from the n-th batch on, as
    an iterator that had already yielded n batches would (a resumed run sees the same data).

    ``augment``: every problem of an epoch is shown under one of the 8 symmetries of the
    square (``symmetry``; map, state and ground truth together), drawn per epoch from ``key``.
    The ground truth stays exact: a rotated or mirrored map has the rotated or mirrored
    optimal paths."""
    P = len(data["start"])
    if P < batch_size:
        raise ValueError(f"batch_size={batch_size} exceeds the {P} problems selected")
    s = data["heuristic"].shape[-1]
    scale = float(data["scale"])
    per_epoch = P // batch_size
    epoch, i0 = divmod(start, per_epoch)
    while True:
        k_epoch = jax.random.fold_in(key, epoch)
        perm = np.asarray(jax.random.permutation(k_epoch, P))
        if augment:  # a device call an epoch: made only when used
            sym = np.asarray(jax.random.randint(jax.random.fold_in(k_epoch, 1), (P,), 0, 8))
        for i in range(i0 * batch_size, per_epoch * batch_size, batch_size):
            b = perm[i : i + batch_size]
            out = dict(
                map=data["maps_model"][b, ..., None].astype(np.float32),
                state=state_images(
                    data["start"][b] * scale, data["goal"][b] * scale, s, disk_radius
                ),
                heuristic=(data["heuristic"][b, ..., None] / np.float32(255)),
            )
            if augment:
                out = {k: symmetry(v, sym[b]) for k, v in out.items()}
            yield out
        epoch, i0 = epoch + 1, 0
