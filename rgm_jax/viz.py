"""Figures. Matplotlib only here, with the non-interactive backend, so nothing opens a window."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402


def draw_plan(ax, occ_HxW, start_2, goal_2, *, tree=None, path_Px2=None, heuristic_HxW=None,
              title: str | None = None):
    """Map (black = obstacle), heuristic (yellow), tree (grey), path (green), start/goal."""
    H, W = occ_HxW.shape
    ax.imshow(~np.asarray(occ_HxW), cmap="gray", vmin=0, vmax=1, extent=(0, W, H, 0),
              interpolation="nearest")
    if heuristic_HxW is not None:
        h = np.asarray(heuristic_HxW, np.float32)
        h = h / max(float(h.max()), 1e-12)
        rgba = np.zeros(h.shape + (4,), np.float32)
        rgba[..., :3] = (1.0, 0.85, 0.0)
        rgba[..., 3] = 0.6 * h
        ax.imshow(rgba, extent=(0, W, H, 0), interpolation="nearest")
    if tree is not None:
        n = int(tree.n)
        x, y, par = np.asarray(tree.x)[:n], np.asarray(tree.y)[:n], np.asarray(tree.parent)[:n]
        segs = np.stack([np.stack([x[par], y[par]], -1), np.stack([x, y], -1)], 1)[1:]
        ax.add_collection(LineCollection(segs, colors="0.55", linewidths=0.4))
    if path_Px2 is not None and len(path_Px2):
        p = np.asarray(path_Px2)
        ax.plot(p[:, 0], p[:, 1], color="tab:green", lw=2)
    ax.plot(*start_2, "o", color="tab:red", ms=7)
    ax.plot(*goal_2, "o", color="limegreen", mec="k", ms=7)
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def save_plan_figure(path, occ_HxW, start_2, goal_2, **kw) -> None:
    fig, ax = plt.subplots(figsize=(5, 5 * occ_HxW.shape[0] / occ_HxW.shape[1]))
    draw_plan(ax, occ_HxW, start_2, goal_2, **kw)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
