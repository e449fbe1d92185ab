"""What the exact geometry costs on the CPU: the float64 segment checker, the visibility-graph
optimum and the lattice distance field (numpy/scipy; what the evaluation and the ground truth
spend outside the planner). Medians of repeated calls on random maps, 25 % blocked.

    python experiments/bench_geometry.py        # -> experiments/results/geometry_bench.{json,md}
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from rgm_jax import geometry, machine
from rgm_jax.io_utils import write_json_atomic, write_text_atomic

HERE = Path(__file__).parent


def _free_point(rng, occ) -> np.ndarray:
    free = np.argwhere(~occ)
    r, c = free[rng.integers(len(free))]
    return np.array([c, r]) + rng.uniform(0.05, 0.95, 2)


def _median_s(repeats: int, fn, *args) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    a = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    rows = {}
    for n in (64, 201):
        occ = rng.random((n, n)) < 0.25
        p0, p1 = rng.uniform(0, n, (100_000, 2)), rng.uniform(0, n, (100_000, 2))
        s, g = _free_point(rng, occ), _free_point(rng, occ)
        geometry.distance_field(occ, s)  # warm caches (the lattice's move tables)
        rows[f"{n}x{n}"] = dict(
            segments_100k_s=_median_s(a.repeats, geometry.segments_free_np, occ, p0, p1),
            distance_field_s=_median_s(a.repeats, geometry.distance_field, occ, s),
            optimal_cost_s=_median_s(a.repeats, geometry.optimal_cost, occ, s, g),
            corridor_s=_median_s(a.repeats, geometry.corridor, occ, s, g, 0.1))
    res = dict(repeats=a.repeats, sizes=rows, machine=machine.describe())
    write_json_atomic(a.out / "geometry_bench.json", res)
    md = ["# Exact geometry on the CPU", "",
          f"Median of {a.repeats} calls, one random map a size (25 % of cells blocked), one "
          f"start and goal; {machine.one_line(res['machine'])}.", "",
          "| map | 100 000 segments (s) | distance field (ms) | exact optimum (ms) | "
          "corridor (ms) |", "| --- | --- | --- | --- | --- |"]
    for k, r in rows.items():
        md.append(f"| {k} | {r['segments_100k_s']:.2f} | {r['distance_field_s'] * 1e3:.1f} | "
                  f"{r['optimal_cost_s'] * 1e3:.1f} | {r['corridor_s'] * 1e3:.1f} |")
    write_text_atomic(a.out / "geometry_bench.md", "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
