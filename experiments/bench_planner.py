"""Benchmark the batched jnp RRT* against OMPL's RRTstar and a NumPy RRT* on the same problems.

    python experiments/bench_planner.py            # full run: experiments/results/bench.{json,md}
    python experiments/bench_planner.py --quick --out /tmp/bench_quick

Needs the [bench] extra for OMPL (``pip install -e '.[bench]'``); without it the OMPL rows are
skipped. Runs unchanged on a GPU (the planner uses ``jax.devices()``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rgm_jax.distributed import split_cpu_into_devices

split_cpu_into_devices()  # before jax loads: one XLA CPU device per core, problems sharded

from rgm_jax.bench import run_planner_bench  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).parent / "results",
        help="output folder for bench.json and bench.md (default: experiments/results)",
    )
    ap.add_argument("--quick", action="store_true", help="small smoke-test run")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    d = run_planner_bench(a.out, quick=a.quick, seed=a.seed)
    sp = ", ".join(f"B={b}: {v:.3f}x" for b, v in d["speedup_vs_ompl"].items())
    ompl = d["ompl"].get("it_s")
    print(
        f"[{d['machine']['backend']}/{d['machine']['cpu_affinity']} cores] OMPL {ompl:.0f} it/s; "
        if ompl
        else "[no OMPL] ",
        end="",
    )
    print(
        "jnp aggregate it/s: "
        + ", ".join(f"B={b}: {r['it_s_aggregate']:.0f}" for b, r in d["jnp"].items())
        + f"; speedup_vs_ompl (per core): {sp or 'n/a'}; wrote {a.out}/bench.json, bench.md "
        f"in {d['total_wall_s']:.0f} s"
    )


if __name__ == "__main__":
    main()
