"""How good a heuristic is, before any planning, and the exact optima planning is measured against.

Heuristic quality (``heuristic_metrics``), per problem, with H = {cells with h > threshold}:

- ``mass_on_obstacles``: the share of the heuristic's mass (sum of h) on obstacle cells;
  ``safe``: no cell of H is an obstacle;
- ``connected``: H's free cells plus the start and goal cells hold a 4-connected chain from
  the start cell to the goal cell (``ground_truth.connects``), as the problems and the planner's
  grid are 4-connected; ``connected_8`` allows corner steps (what earlier tables reported);
- ``iou``, ``dice``: H against the ground truth's cells > 0.5 (whichever the dataset holds);
  ``iou_corridor``: H against the near-optimal corridor (cells on a path within
  ``EvalConfig.corridor_eps`` of the optimum, ``geometry.corridor``), so that IoU is known
  against both ground truths;
  ``area_ratio``: |H| / free cells.
"""

from __future__ import annotations

import numpy as np

from rgm_jax import geometry
from rgm_jax.data import ground_truth
from rgm_jax.evaluate.results import Scores


def heuristic_metrics(h_BxSxS, occ_BxSxS, start_Bx2, goal_Bx2, gt_BxSxS=None,
                      threshold: float = 0.5) -> Scores:
    """Per-problem scores ``[B]`` of heuristics ``h`` in [0, 1] on maps ``occ`` (True =
    obstacle), start and goal in the same cells; IoU and Dice only with a ground truth."""
    h = np.asarray(h_BxSxS, np.float32)
    occ = np.asarray(occ_BxSxS, bool)
    if h.shape != occ.shape or h.ndim != 3:
        raise ValueError(f"h_BxSxS {h.shape} and occ_BxSxS {occ.shape} must be equal [B, s, s]")
    H = h > threshold
    ax = (1, 2)
    safe = ~(H & occ).any(ax)
    conn = np.array([ground_truth.connects(H[b] & ~occ[b], start_Bx2[b], goal_Bx2[b], 4)
                     for b in range(len(h))])
    out = dict(
        mass_on_obstacles=(h * occ).sum(ax) / np.maximum(h.sum(ax), 1e-12),
        safe=safe, connected=conn, safe_and_connected=safe & conn,
        connected_8=np.array([ground_truth.connects(H[b] & ~occ[b], start_Bx2[b], goal_Bx2[b])
                              for b in range(len(h))]),
        area_ratio=H.sum(ax) / np.maximum((~occ).sum(ax), 1),
    )
    if gt_BxSxS is not None:
        G = np.asarray(gt_BxSxS) > 0.5
        out["iou"] = iou(H, G)
        out["dice"] = 2 * (H & G).sum(ax) / np.maximum(H.sum(ax) + G.sum(ax), 1)
    return Scores(**out)


def iou(A_BxSxS, B_BxSxS) -> np.ndarray:
    """Per problem ``[B]``: |A & B| / |A | B| of two cell sets (0 where both are empty)."""
    ax = (1, 2)
    return (A_BxSxS & B_BxSxS).sum(ax) / np.maximum((A_BxSxS | B_BxSxS).sum(ax), 1)


def optimal_costs(occ_BxHxW, start_Bx2, goal_Bx2) -> np.ndarray:
    """Exact optimal path lengths ``[B]`` (visibility graph; inf if unreachable)."""
    return np.array([geometry.optimal_cost(o, s, g)[0]
                     for o, s, g in zip(occ_BxHxW, start_Bx2, goal_Bx2, strict=True)])
