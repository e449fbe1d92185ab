"""Inference: from a map, a start and a goal to a trained model's heuristic.

The model's T outputs for a batch (``predict``, on ``train.generate_jit``) and the heuristic
for one map of any size (``heuristic_for``), through the encodings the dataset and training use
(``rgm_jax.encodings``).
"""

from __future__ import annotations

import jax
import numpy as np

from rgm_jax.data import problems
from rgm_jax.encodings import model_maps, model_points, state_images
from rgm_jax.train.step import TrainState, generate_jit


def predict(state: TrainState, maps_BxSxS, start_Bx2, goal_Bx2, key, *,
            disk_radius: float = 2.0, batch: int = 64, steps: int | None = None) -> np.ndarray:
    """The generator's outputs ``[steps, B, s, s]`` (eval-mode BatchNorm; ``steps`` None: the
    config's ``infer_steps``) for maps at the model's resolution, start and goal in model
    cells, ``batch`` problems a call."""
    s = state.config.size
    occ = np.asarray(maps_BxSxS)
    if occ.shape[1:] != (s, s):
        raise ValueError(f"maps_BxSxS must be [B, {s}, {s}] for this model, got {occ.shape}")
    out = []
    for i in range(0, len(occ), batch):
        sl = slice(i, i + batch)
        q = state_images(np.asarray(start_Bx2)[sl], np.asarray(goal_Bx2)[sl], s, disk_radius)
        m = occ[sl, ..., None].astype(np.float32)
        out.append(np.asarray(generate_jit(state, m, q, jax.random.fold_in(key, i), steps))[..., 0])
    return np.concatenate(out, axis=1)


def heuristic_for(state: TrainState, occ_HxW, start_2, goal_2, key: jax.Array | None = None, *,
                  disk_radius: float = 2.0) -> np.ndarray:
    """The heuristic ``[H, W]`` float32 in [0, 1] for one problem on a map ``occ_HxW`` (bool,
    True = obstacle) with start and goal ``(x, y)`` in its cells. The map is brought to the
    model's ``s x s`` by ``model_maps`` (a non-square map is stretched), start and goal scaled
    with it; h_T is resized back linearly. Raises ValueError (naming the point) for a start or
    goal off the map or in an obstacle, or equal to each other."""
    occ = np.asarray(occ_HxW, bool)
    if occ.ndim != 2:
        raise ValueError(f"occ_HxW must be 2-D [H, W], got shape {occ.shape}")
    s_xy, g_xy = problems.make_problem(occ, start_2, goal_2)
    H, W = occ.shape
    size = state.config.size
    key = jax.random.key(0) if key is None else key
    h = predict(state, model_maps(occ[None], size), model_points(s_xy[None], (H, W), size),
                model_points(g_xy[None], (H, W), size), key, disk_radius=disk_radius)[-1, 0]
    if (H, W) != (size, size):
        h = np.asarray(jax.image.resize(h, (H, W), "linear"))
    return np.clip(h, 0.0, 1.0).astype(np.float32)
