"""Draw the five map families and measure them.

    python experiments/fig_map_families.py                 # experiments/results/map_families.*
    python experiments/fig_map_families.py --keys 50 --out /tmp/maps

Writes ``map_families.png``: per family (rows) four maps at 64 x 64 with one sampled problem
each (start red, goal blue), and the first map's key again at 201 x 201 (the layout must be the
same). Writes ``map_families.json``: per family over ``--keys`` keys at 64 x 64, the obstacle
fraction (mean, min, max), the largest 4-connected free component as a fraction of all cells
(min), the number of free components (max), and the 64-vs-128 layout agreement (min).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import ndimage  # noqa: E402

from rgm_jax.data import maps, problems


def measure(family: str, n_keys: int) -> dict:
    """Statistics of ``n_keys`` maps of ``family`` at 64 x 64 (keys ``jax.random.key(i)``)."""
    frac, largest, n_comp, agree = [], [], [], []
    for i in range(n_keys):
        k = jax.random.key(i)
        occ = maps.generate(family, k, 64)
        lab, n = ndimage.label(~occ)
        frac.append(float(occ.mean()))
        largest.append(float(np.bincount(lab.ravel())[1:].max() / occ.size))
        n_comp.append(int(n))
        fine = maps.generate(family, k, 128).reshape(64, 2, 64, 2).mean(axis=(1, 3)) >= 0.5
        agree.append(float((fine == occ).mean()))
    return {
        "obstacle_fraction": {"mean": np.mean(frac), "min": min(frac), "max": max(frac)},
        "largest_free_component_min": min(largest),
        "free_components_max": max(n_comp),
        "agreement_64_vs_128_min": min(agree),
    }


def draw(path: Path) -> None:
    fams = maps.FAMILIES
    fig, axes = plt.subplots(len(fams), 5, figsize=(10, 2.1 * len(fams)))
    cfg = problems.ProblemConfig()
    for r, fam in enumerate(fams):
        for c in range(5):
            ax = axes[r, c]
            k = jax.random.fold_in(jax.random.key(2024), min(c, 3) if c < 4 else 0)
            size = 201 if c == 4 else 64
            occ = maps.generate(fam, k, size)
            ax.imshow(occ, cmap="gray_r", vmin=0, vmax=1, interpolation="nearest",
                      extent=(0, size, size, 0))
            s, g = problems.sample_problem(occ, jax.random.fold_in(k, 1), cfg, name=fam)
            ax.plot(*s, "o", color="red", ms=4)
            ax.plot(*g, "o", color="blue", ms=4)
            ax.set_xticks([])
            ax.set_yticks([])
            if c == 0:
                ax.set_ylabel(fam)
            if r == 0:
                ax.set_title("64 x 64" if c < 4 else "col. 1 at 201 x 201", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    ap.add_argument("--keys", type=int, default=200, help="keys per family for the statistics")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    draw(args.out / "map_families.png")
    stats = {fam: measure(fam, args.keys) for fam in maps.FAMILIES}
    (args.out / "map_families.json").write_text(json.dumps(stats, indent=2, default=float) + "\n")
    for fam, st in stats.items():
        f = st["obstacle_fraction"]
        print(f"{fam:8s} obstacles {f['mean']:.3f} [{f['min']:.3f}, {f['max']:.3f}]  largest "
              f"free component >= {st['largest_free_component_min']:.3f}  components <= "
              f"{st['free_components_max']}  64/128 agreement >= "
              f"{st['agreement_64_vs_128_min']:.3f}")


if __name__ == "__main__":
    main()
