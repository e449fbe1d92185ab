"""Ground-truth heuristics: the union of 50 RRT paths (the paper) or the near-optimal corridor.

Both return bool masks ``[P, H, W]`` at the planning resolution (``encodings.to_model_res``
brings a mask to the network's resolution). Every mask pixel is free and the mask joins start
and goal.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import scipy.ndimage

from rgm_jax import geometry
from rgm_jax.planner.batch import run
from rgm_jax.planner.config import PlannerConfig


@dataclasses.dataclass(frozen=True)
class GroundTruthConfig:
    """``method``: "rrt50" (the paper) or "corridor" (cells within (1 + eps) of the optimum).

    rrt50: ``runs`` RRT runs per problem, ``iterations`` each, extension ``step_frac`` times the
    map side (3 cells at 64 x 64), paths drawn ``line_width`` cells wide. A problem is kept
    only if at least ``min_success`` of its runs found a path within the budget (its mask is the
    union of those paths); the others are dropped and reported with their success rate.

    ``downsample``: how a mask planned on a finer grid reaches the model's
    (``encodings.to_model_res``).
    "area" averages, so a one-cell path on a 201 grid comes out at 0.16-0.30 on a 64 grid and
    passes ``> 0.5`` only where paths overlap; "max" marks every model cell a path crosses.
    """

    method: Literal["rrt50", "corridor"] = "rrt50"
    runs: int = 50
    iterations: int = 10000  # mazes at 64 x 64 need it (docs/data.md: fewer left mazes unsolved)
    step_frac: float = 3 / 64
    line_width: float = 1.0
    min_success: float = 0.9
    eps: float = 0.1
    max_path: int = 512  # path points kept per run; a longer path counts as a failed run
    downsample: Literal["area", "max"] = "area"

    def __post_init__(self):
        if self.method not in ("rrt50", "corridor"):
            raise ValueError(f"GroundTruthConfig.method={self.method!r}: 'rrt50' or 'corridor'")
        if self.runs < 1 or self.iterations < 100 or self.iterations % 100:
            raise ValueError("GroundTruthConfig: runs >= 1 and iterations a multiple of 100")
        if self.downsample not in ("area", "max"):
            raise ValueError(f"GroundTruthConfig.downsample={self.downsample!r}: 'area' or 'max'")
        if not (0 < self.min_success <= 1) or self.line_width < 1 or self.eps < 0:
            raise ValueError("GroundTruthConfig: min_success in (0, 1], line_width >= 1, eps >= 0")

    def planner(self, H: int, W: int) -> PlannerConfig:
        return PlannerConfig(algorithm="rrt", iterations=self.iterations,
                             max_nodes=self.iterations + 1, step=self.step_frac * max(H, W),
                             stop_at_first=True, record_every=100, keep_tree=False,
                             max_path=self.max_path)


def _paint_paths(occ_HxW, paths, line_width: float) -> np.ndarray:
    """Cells the polylines pass through (sampled every 0.1 cell), widened to ``line_width``."""
    H, W = occ_HxW.shape
    mask = np.zeros((H, W), bool)
    for p in paths:
        a, b = p[:-1], p[1:]
        n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / 0.1).astype(int), 1)
        t = np.concatenate([np.arange(k + 1) / k for k in n])
        seg = np.repeat(np.arange(len(n)), n + 1)
        pts = a[seg] + (b[seg] - a[seg]) * t[:, None]
        c = np.clip(np.floor(pts[:, 0]).astype(int), 0, W - 1)
        r = np.clip(np.floor(pts[:, 1]).astype(int), 0, H - 1)
        mask[r, c] = True
    if line_width > 1:
        rad = (line_width - 1) / 2
        k = int(np.ceil(rad))
        yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
        mask = scipy.ndimage.binary_dilation(mask, structure=(xx**2 + yy**2) <= rad**2 + 1e-9)
    # A path along an obstacle's edge samples points on the edge, whose floor may be the
    # obstacle cell: the mask keeps free cells only.
    return mask & ~occ_HxW


def rrt50(occ_PxHxW, start_Px2, goal_Px2, key, cfg: GroundTruthConfig = GroundTruthConfig()):
    """The paper's ground truth: union of the paths of ``cfg.runs`` RRT runs per problem.

    One batched planner call for all problems and runs. Returns ``(mask [P, H, W] bool,
    success_rate [P])``; a problem whose success rate is below ``cfg.min_success`` gets an
    all-False mask (callers drop it and report it).
    """
    occ = np.asarray(occ_PxHxW, bool)
    P, H, W = occ.shape
    keys = jax.random.split(key, (cfg.runs, P))
    # Blocks of 64 problems (the last padded by repeating a problem): blocks share a few
    # compiled planners, and peak memory stays bounded. One call over 256 problems x 50 runs
    # peaked at 1.7 GB RSS against 0.7 GB for 64, though XLA's own memory analysis of either
    # is under 15 MB: something in the CPU runtime grows with the loop's length.
    # The last block is padded to a multiple of 16 only, so a small shard wastes little.
    blk = 64
    tail = P % blk
    pad = np.r_[np.arange(P), np.full((-tail % 16) if tail else 0, P - 1)]
    keys = jnp.concatenate([keys, keys[:, pad[P:]]], axis=1)
    # The problems are valid by construction (``problems.sample_problems`` checked them), so
    # the planner's core is called past its front door's host checks.
    starts = jnp.asarray(np.asarray(start_Px2, np.float32)[pad])
    goals = jnp.asarray(np.asarray(goal_Px2, np.float32)[pad])
    parts = []
    for i in range(0, len(pad), blk):
        sl = pad[i:i + blk]
        opt = jnp.full((len(sl),), jnp.inf, jnp.float32)
        parts.append(jax.device_get(run(jnp.asarray(occ[sl]), starts[i:i + blk],
                                        goals[i:i + blk], None, keys[:, i:i + blk], opt,
                                        cfg.planner(H, W))))
    res = jax.tree.map(lambda *x: np.concatenate(x, axis=1)[:, :P], *parts)
    ok = res.success & (res.path_len <= cfg.max_path)
    rate = ok.mean(axis=0)
    masks = np.zeros((P, H, W), bool)
    for b in range(P):
        if rate[b] < cfg.min_success:
            continue
        paths = [res.path[s, b, : res.path_len[s, b]].astype(np.float64)
                 for s in range(cfg.runs) if ok[s, b]]
        masks[b] = _paint_paths(occ[b], paths, cfg.line_width)
    return masks, rate


def corridor(occ_PxHxW, start_Px2, goal_Px2, cfg: GroundTruthConfig = GroundTruthConfig()):
    """Near-optimal corridor per problem (``geometry.corridor``): ``(mask [P, H, W], ok [P])``."""
    occ = np.asarray(occ_PxHxW, bool)
    masks = np.stack([geometry.corridor(o, s, g, cfg.eps)
                      for o, s, g in zip(occ, np.asarray(start_Px2), np.asarray(goal_Px2),
                                         strict=True)])
    return masks, masks.any(axis=(1, 2)).astype(np.float64)


def compute(occ_PxHxW, start_Px2, goal_Px2, key, cfg: GroundTruthConfig):
    """Dispatch on ``cfg.method``: ``(mask [P, H, W] bool, quality [P])`` (quality = success
    rate for rrt50, 1/0 for corridor)."""
    if cfg.method == "rrt50":
        return rrt50(occ_PxHxW, start_Px2, goal_Px2, key, cfg)
    return corridor(occ_PxHxW, start_Px2, goal_Px2, cfg)


def connects(mask_HxW: np.ndarray, start_2, goal_2, connectivity: int = 8) -> bool:
    """Whether the mask (plus the start and goal cells) holds a chain of cells from the start
    cell to the goal cell, neighbours sharing a side (``connectivity`` 4) or a side or a corner
    (8)."""
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity={connectivity!r}: 4 or 8")
    m = np.asarray(mask_HxW, bool).copy()
    H, W = m.shape
    cells = []
    for p in (start_2, goal_2):
        c, r = min(int(p[0]), W - 1), min(int(p[1]), H - 1)
        m[r, c] = True
        cells.append((r, c))
    structure = np.ones((3, 3), bool) if connectivity == 8 else None  # None: 4-connected
    lab, _ = scipy.ndimage.label(m, structure=structure)
    return lab[cells[0]] == lab[cells[1]] != 0
