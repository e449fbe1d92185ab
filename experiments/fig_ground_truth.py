"""Ground truth per map family, as the paper's Fig. 2: map, start, goal and the heuristic.

    python experiments/fig_ground_truth.py [--out experiments/results] [--seed 0]

For two problems of every family at 64 x 64: the union of 50 RRT paths (the paper's
ground truth) and the near-optimal corridor (eps 0.1) beside it, with the exact optimal
path. Writes ``ground_truth.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rgm_jax.machine import split_cpu_into_devices

split_cpu_into_devices()

import jax  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rgm_jax import geometry, viz  # noqa: E402
from rgm_jax.data import ground_truth, maps, problems  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    occ, st, gl, fam = [], [], [], []
    for i, f in enumerate(maps.FAMILIES):
        for j in range(2):
            k_map, k_prob = jax.random.split(jax.random.fold_in(jax.random.key(a.seed), 10 * i + j))
            o = maps.generate(f, k_map, 64)
            s, g = problems.sample_problem(o, k_prob)
            occ.append(o)
            st.append(s)
            gl.append(g)
            fam.append(f)
    occ, st, gl = np.stack(occ), np.stack(st), np.stack(gl)
    cfg = ground_truth.GroundTruthConfig()
    rrt, rate = ground_truth.rrt50(occ, st, gl, jax.random.key(a.seed + 1), cfg)
    corr, _ = ground_truth.corridor(occ, st, gl, cfg)
    n = len(occ)
    fig, axs = plt.subplots(4, n // 2, figsize=(2.2 * n / 2, 9.2))
    for b in range(n):
        col, row = b // 2, 2 * (b % 2)
        opt_path = geometry.optimal_cost(occ[b], st[b], gl[b])[1]
        viz.draw_plan(axs[row, col], occ[b], st[b], gl[b], heuristic_HxW=rrt[b],
                      title=f"{fam[b]}: rrt50 ({rate[b]:.0%} ok)")
        viz.draw_plan(axs[row + 1, col], occ[b], st[b], gl[b], path_Px2=opt_path,
                      heuristic_HxW=corr[b], title="corridor + optimum")
    fig.tight_layout()
    a.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out / "ground_truth.png", dpi=110)
    print(f"wrote {a.out / 'ground_truth.png'}")


if __name__ == "__main__":
    main()
