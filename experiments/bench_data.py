"""How fast the dataset pipeline is: ground truth per second, the iterator, the build.

    python experiments/bench_data.py [--small-build DIR] [--out experiments/results]

Measures, side by side in one process: rrt50 and corridor problems per second at the small
preset's planning resolution (64) and the paper's (201), and the batch iterator's batches per
second, and extrapolates the paper preset's build from its rrt50 rate; with ``--small-build
DIR`` (a finished ``rgm-jax data build --preset small``) it also reports that build's wall
time from DIR/build_time.json.
Writes ``data_bench.json`` and ``data_bench.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from rgm_jax.machine import split_cpu_into_devices

split_cpu_into_devices()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from rgm_jax import data, machine  # noqa: E402
from rgm_jax.data import ground_truth, maps, problems  # noqa: E402
from rgm_jax.io_utils import write_json_atomic  # noqa: E402


def _problems(res: int, n: int, seed: int):
    fams = maps.MapSplit().train
    occ, st, gl = [], [], []
    for i in range(n):
        k_map, k_prob = jax.random.split(jax.random.fold_in(jax.random.key(seed), i))
        o = maps.generate(fams[i % len(fams)], k_map, res)
        a, b = problems.sample_problem(o, k_prob)
        occ.append(o)
        st.append(a)
        gl.append(b)
    return np.stack(occ), np.stack(st), np.stack(gl)


def _rate(fn, n: int, reps: int = 2) -> float:
    fn()  # compile / warm up
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return n / float(np.median(ts))


def _gt_rates(preset: data.DatasetConfig, n: int) -> dict:
    occ, st, gl = _problems(preset.plan_res, n, 0)
    gt, k = preset.gt, jax.random.key(1)
    return dict(
        plan_res=preset.plan_res,
        problems=n,
        rrt_runs=gt.runs,
        rrt_iterations=gt.iterations,
        # A run's length varies a lot with the problem and the machine: the median of three.
        rrt50_problems_per_s=_rate(lambda: ground_truth.rrt50(occ, st, gl, k, gt), n, reps=3),
        corridor_problems_per_s=_rate(lambda: ground_truth.corridor(occ, st, gl, gt), n),
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    ap.add_argument("--small-build", type=Path)
    a = ap.parse_args(argv)
    res = {}
    for name, n in (("small", 32), ("paper", 32)):
        res[name] = _gt_rates(data.PRESETS[name], n)
    # The iterator, on a synthetic in-memory dataset of the small preset's shape.
    P, s = 1024, 64
    rng = np.random.default_rng(0)
    fake = dict(
        maps_model=rng.random((P, s, s)) < 0.2,
        heuristic=rng.integers(0, 256, (P, s, s), dtype=np.uint8),
        start=rng.random((P, 2)).astype(np.float32) * s,
        goal=rng.random((P, 2)).astype(np.float32) * s,
        scale=np.float32(1.0),
    )
    it = data.batches(fake, jax.random.key(0), 32)
    next(it)
    t = time.perf_counter()
    for _ in range(100):
        next(it)
    res["iterator"] = dict(batch_size=32, resolution=s,
                           batches_per_s=100 / (time.perf_counter() - t))
    n_paper = sum(p.maps * p.pairs for p in data.PRESETS["paper"].parts)
    res["build"] = dict(
        paper_problems=n_paper,
        paper_extrapolated_h=n_paper / res["paper"]["rrt50_problems_per_s"] / 3600,
        note="paper extrapolated from the measured rrt50 rate at 201 x 201 (ground truth "
        "dominates the build)",
    )
    if a.small_build:
        bt = json.loads((a.small_build / "build_time.json").read_text())
        res["build"].update(
            small_wall_s=bt["wall_s"],
            small_problems=sum(s.report["problems"] for s in data.open(a.small_build).shards),
        )
    res["machine"] = machine.describe()
    a.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(a.out / "data_bench.json", res)
    lines = ["# Dataset pipeline speed", "",
             f"Machine: {machine.one_line(res['machine'])}", "",
             "| preset | plan res | rrt50 problems/s | corridor problems/s | runs x budget |",
             "|---|---:|---:|---:|---:|"]
    for name in ("small", "paper"):
        r = res[name]
        lines.append(f"| {name} | {r['plan_res']} | {r['rrt50_problems_per_s']:.2f} | "
                     f"{r['corridor_problems_per_s']:.1f} | {r['rrt_runs']} x "
                     f"{r['rrt_iterations']} |")
    lines += ["", f"Iterator: {res['iterator']['batches_per_s']:.0f} batches/s of 32 x 64 x 64 "
              "(map, state, heuristic), on one core, from memory."]
    b = res["build"]
    small = (f"`rgm-jax data build --preset small`: {b['small_wall_s']:.0f} s for "
             f"{b['small_problems']} problems. " if "small_wall_s" in b else "")
    lines += ["", f"{small}`paper` ({b['paper_problems']} problems at 201 x 201): about "
              f"{b['paper_extrapolated_h']:.1f} h extrapolated ({b['note']})."]
    (a.out / "data_bench.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
