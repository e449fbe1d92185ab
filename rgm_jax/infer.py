"""A trained model's heuristic for a map of any size: resample to the model's input, run the T
recurrent steps, bring h_T back to the map's cells."""

from __future__ import annotations

import jax
import numpy as np

from rgm_jax import evaluate, ground_truth, problems
from rgm_jax.train import TrainState


def heuristic_for(state: TrainState, occ_HxW, start_2, goal_2, key: jax.Array | None = None, *,
                  disk_radius: float = 2.0) -> np.ndarray:
    """The heuristic ``[H, W]`` float32 in [0, 1] for one problem on a map ``occ_HxW`` (bool,
    True = obstacle) with start and goal ``(x, y)`` in its cells. The map is area-resampled to
    the model's ``s x s`` (a non-square map is stretched), start and goal scaled with it; h_T
    is resized back linearly. Raises ValueError (naming the point) for a start or goal off the
    map or in an obstacle, or equal to each other."""
    occ = np.asarray(occ_HxW, bool)
    if occ.ndim != 2:
        raise ValueError(f"occ_HxW must be 2-D [H, W], got shape {occ.shape}")
    s_xy, g_xy = problems.make_problem(occ, start_2, goal_2)
    H, W = occ.shape
    size = state.config.size
    scale = np.array([size / W, size / H])
    occ_m = ground_truth.to_model_res(occ[None], size) > 0.5 if (H, W) != (size, size) \
        else occ[None]
    key = jax.random.key(0) if key is None else key
    h = evaluate.predict(state, occ_m, (s_xy * scale)[None], (g_xy * scale)[None], key,
                         disk_radius=disk_radius)[-1, 0]
    if (H, W) != (size, size):
        h = np.asarray(jax.image.resize(h, (H, W), "linear"))
    return np.clip(h, 0.0, 1.0).astype(np.float32)
