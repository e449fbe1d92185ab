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


def save_recurrent_figure(path, map_BxSxS, state_BxSxSx2, h_TxBxSxS, gt_BxSxS,
                          title: str | None = None) -> None:
    """One row per example: the map with start (red) and goal (green), the T recurrent
    outputs h_1..h_T, and the ground truth (the paper's figure of recurrent outputs)."""
    h = np.asarray(h_TxBxSxS)
    T, B = h.shape[:2]
    fig, axes = plt.subplots(B, T + 2, figsize=(1.6 * (T + 2), 1.6 * B), squeeze=False)
    for b in range(B):
        rgb = np.repeat(1.0 - np.asarray(map_BxSxS[b], np.float32)[..., None], 3, -1)
        st = np.asarray(state_BxSxSx2[b]) > 0.5
        rgb[st[..., 0]] = (0.85, 0.1, 0.1)
        rgb[st[..., 1]] = (0.1, 0.7, 0.1)
        panels = [("input", rgb)] + [(f"h{t + 1}", h[t, b]) for t in range(T)]
        panels.append(("ground truth", np.asarray(gt_BxSxS[b])))
        for ax, (name, img) in zip(axes[b], panels, strict=True):
            ax.imshow(img, cmap="magma", vmin=0, vmax=1, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if b == 0:
                ax.set_title(name, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def save_four_maps(path, occ_BxHxW, start_Bx2, goal_Bx2, h_BxSxS, oracle_BxSxS, names) -> None:
    """Top row: each map with the model's heuristic; bottom row: with the ground truth."""
    B = len(names)
    fig, axes = plt.subplots(2, B, figsize=(3 * B, 6), squeeze=False)
    for b, name in enumerate(names):
        for row, (h, what) in enumerate(((h_BxSxS, "model"), (oracle_BxSxS, "ground truth"))):
            draw_plan(axes[row, b], occ_BxHxW[b], start_Bx2[b], goal_Bx2[b],
                      heuristic_HxW=_to_map(h[b], occ_BxHxW[b].shape), title=f"{name}: {what}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _to_map(h_SxS, shape):
    """A heuristic at the model's resolution shown on a map of ``shape`` (nearest cells)."""
    h = np.asarray(h_SxS)
    r = (np.arange(shape[0]) * h.shape[0] // shape[0])[:, None]
    c = (np.arange(shape[1]) * h.shape[1] // shape[1])[None, :]
    return h[r, c]


def save_box_plots(path, runs: dict, names, methods, fields, budget: int) -> None:
    """One panel per field (e.g. first-solution iteration, iterations to within 5 %), boxes per
    map and method side by side (``runs[method][field]``: ``[S, B]``, B = len(names))."""
    save_iteration_boxes(path, {f: {m: {n: np.asarray(runs[m][f])[:, b]
                                        for b, n in enumerate(names)} for m in methods}
                                for f in fields}, budget)


def save_speedup_boxes(path, ratios: dict, title: str = "") -> None:
    """Box plots of per-problem speedups (RRT* median iterations / the method's), one box per
    (set, method, target): ``ratios[set][f"{method} {target}"] = [B]`` (inf and 0 drawn at
    the axis ends, nan left out)."""
    sets = list(ratios)
    keys = sorted({k for r in ratios.values() for k in r})
    fig, ax = plt.subplots(figsize=(max(6, 1.4 * len(sets) * len(keys) / 2), 4))
    colors = ("tab:orange", "tab:green", "tab:blue", "tab:purple", "tab:gray", "tab:red")
    w = 0.8 / len(keys)
    for j, k in enumerate(keys):
        data = []
        for s in sets:
            x = np.asarray(ratios[s].get(k, []), np.float64)
            x = x[~np.isnan(x)]
            data.append(np.clip(x, 1 / 64, 64) if len(x) else [np.nan])
        pos = np.arange(len(sets)) + (j - (len(keys) - 1) / 2) * w
        bp = ax.boxplot(data, positions=pos, widths=w * 0.9, patch_artist=True,
                        showfliers=False)
        for patch in bp["boxes"]:
            patch.set_facecolor(colors[j % len(colors)])
        ax.plot([], [], color=colors[j % len(colors)], lw=6, label=k)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_yscale("log", base=2)
    ax.set_xticks(np.arange(len(sets)), sets, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("speedup over RRT* (per problem)")
    ax.legend(fontsize=7, ncol=2)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def save_demo_trees(path, occ_BxHxW, start_Bx2, goal_Bx2, h_BxSxS, results: dict, names,
                    labels, iterations: int) -> None:
    """One row per problem: the map with the model's heuristic, then each planner's tree and
    best path (``results[method]``: a ``PlanResult`` with trees, leaves ``[B, ...]``)."""
    import jax

    B, M = len(names), len(results)
    fig, axes = plt.subplots(B, M + 1, figsize=(3 * (M + 1), 3 * B), squeeze=False)
    for b in range(B):
        shape = occ_BxHxW[b].shape
        draw_plan(axes[b, 0], occ_BxHxW[b], start_Bx2[b], goal_Bx2[b],
                  heuristic_HxW=_to_map(h_BxSxS[b], shape), title=f"{names[b]}: heuristic")
        for j, (r, label) in enumerate(zip(results.values(), labels, strict=True)):
            rb = jax.tree.map(lambda x, b=b: x[b], r)
            L = int(rb.path_len)
            cost = f"cost {float(rb.cost):.1f}" if bool(rb.success) else "no path yet"
            draw_plan(axes[b, j + 1], occ_BxHxW[b], start_Bx2[b], goal_Bx2[b], tree=rb.tree,
                      path_Px2=np.asarray(rb.path)[:L] if L else None,
                      heuristic_HxW=_to_map(h_BxSxS[b], shape) if "HRRT" in label else None,
                      title=f"{label}, {iterations} it: {cost}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def save_convergence(path, ratio: dict, iterations: int, stop_at: float | None = None) -> None:
    """Best cost / optimum against iterations: ``ratio[label] = [S, B, R]`` (inf: no path
    yet), the median over runs and problems with the interquartile band.

    ``stop_at``: the runs stopped once within this ratio (nan records from then on). A run
    still going at a record is above it, a stopped one at or below it, so a quantile above it
    is exact and one at or below it is drawn at the line."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, r in ratio.items():
        r = np.asarray(r, np.float64).reshape(-1, np.shape(r)[-1])
        if stop_at is not None:
            r = np.where(np.isnan(r), stop_at, r)
        x = np.arange(1, r.shape[1] + 1) * iterations / r.shape[1]
        q1, med, q3 = np.percentile(r, [25, 50, 75], axis=0, method="nearest")  # inf-safe
        if stop_at is not None:
            q1, med, q3 = (np.maximum(q, stop_at) for q in (q1, med, q3))
        line, = ax.plot(x, np.where(np.isfinite(med), med, np.nan), label=label)
        ok = np.isfinite(q3)
        ax.fill_between(x[ok], q1[ok], q3[ok], color=line.get_color(), alpha=0.2)
    ax.axhline(1.05, color="k", lw=0.8, ls="--")
    if stop_at is not None:
        ax.text(0.99, stop_at, f"runs stop at {stop_at:g}: at or below not run", fontsize=7,
                ha="right", va="bottom", transform=ax.get_yaxis_transform())
    ax.set_xlabel("iterations")
    ax.set_ylabel("best cost / exact optimum")
    ax.set_ylim(0.98, 2.0)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def save_iteration_boxes(path, panels: dict, budget: int) -> None:
    """``panels[title][method][group] = iterations [n]``: one panel per title, boxes per group
    and method side by side; runs that never got there drawn at the budget."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    colors = ("tab:gray", "tab:orange", "tab:green", "tab:blue", "tab:purple")
    for ax, (title, by_method) in zip(axes[0], panels.items(), strict=True):
        groups = list(next(iter(by_method.values())))
        w = 0.8 / len(by_method)
        for j, (m, by_group) in enumerate(by_method.items()):
            pos = np.arange(len(groups)) + (j - (len(by_method) - 1) / 2) * w
            vals = [np.minimum(np.asarray(by_group[g], np.float64), budget) for g in groups]
            bp = ax.boxplot(vals, positions=pos, widths=w * 0.9, patch_artist=True,
                            showfliers=False)
            for patch in bp["boxes"]:
                patch.set_facecolor(colors[j % len(colors)])
            ax.plot([], [], color=colors[j % len(colors)], lw=6, label=m)
        ax.set_xticks(np.arange(len(groups)), groups)
        ax.set_yscale("log")
        ax.set_ylabel(f"iterations (never = {budget})")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def save_heuristic_grid(path, occ_BxHxW, start_Bx2, goal_Bx2, heuristics: dict, names) -> None:
    """One column per problem, one row per heuristic (``heuristics[row] = [B, s, s]`` at any
    resolution, drawn on the map's grid)."""
    rows, B = list(heuristics), len(names)
    fig, axes = plt.subplots(len(rows), B, figsize=(3 * B, 3 * len(rows)), squeeze=False)
    for i, row in enumerate(rows):
        for b, name in enumerate(names):
            draw_plan(axes[i, b], occ_BxHxW[b], start_Bx2[b], goal_Bx2[b],
                      heuristic_HxW=_to_map(heuristics[row][b], occ_BxHxW[b].shape),
                      title=f"{name}: {row}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def save_measure_boxes(path, values: dict, names, measures: dict, budget: int) -> None:
    """The paper's box plots: one row per problem, one column per measure, one box per method
    (``values[method][measure] = [S, B]``; iterations at the budget are runs that never got
    there, lengths are drawn as they are, a run with no path left out)."""
    methods = list(values)
    colors = plt.get_cmap("tab10")
    fig, axes = plt.subplots(len(names), len(measures), squeeze=False,
                             figsize=(2.6 * len(measures), 2.4 * len(names)))
    for b, name in enumerate(names):
        for j, (m, label) in enumerate(measures.items()):
            ax = axes[b, j]
            data = []
            for meth in methods:
                x = np.asarray(values[meth][m], np.float64)[:, b]
                x = x[np.isfinite(x)]
                data.append(x if len(x) else [np.nan])
            bp = ax.boxplot(data, patch_artist=True, showfliers=False, widths=0.7)
            for k, patch in enumerate(bp["boxes"]):
                patch.set_facecolor(colors(k % 10))
            if "iterations" in label and any(np.max(x, initial=0) >= budget for x in data):
                ax.axhline(budget, color="k", lw=0.6, ls=":")  # censored runs sit on it
            ax.set_xticks([])
            ax.tick_params(labelsize=7)
            ax.set_title(f"{name}: {label}", fontsize=8)
    for k, meth in enumerate(methods):
        axes[0, 0].plot([], [], color=colors(k % 10), lw=6, label=meth)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="lower center",
               ncol=min(4, len(methods)), fontsize=7)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)
