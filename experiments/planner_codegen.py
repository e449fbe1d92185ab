"""The planner's programs compiled two ways, side by side: XLA:CPU's defaults against its fusion
emitters off. What the choice costs at compile time and at run time, and whether it changes
results.

    python experiments/planner_codegen.py [--rounds 5] [--out experiments/results]

XLA:CPU emits a loop fusion either with its MLIR fusion emitters (the default) or with its
older LLVM IR emitters (``xla_cpu_use_fusion_emitters=False``). The planner's programs are
hundreds of small fusions inside nested loops, so how fast they compile depends on which.
The machine's load moves between minutes, so both variants are measured side by side: each
round is one process that, per program, traces and lowers it once, compiles it both ways one
after the other (``Lowered.compile(compiler_options=...)``, alternating which goes first from
program to program and round to round), calls each once, waited for, then interleaves their
timed calls. A digest of every output array says whether the two programs give the same
results bit for bit. Reported: per program and variant, the medians over rounds of the compile
and of each process's median call, and their ratios. Writes ``planner_codegen.json`` and
``.md``.

The programs are ``planner.plan_batch_jit``'s (one device): the test suite's size (B 4, 32 x
32, 500 iterations) and the planner benchmark's (64 x 64, 2000 iterations) at B 1, and at B 32
and 256, the share of each of two devices in ``bench_planner.py``'s B 64 and 512.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).parent / "results"

VARIANTS = {"XLA defaults": {}, "fusion emitters off": {"xla_cpu_use_fusion_emitters": False}}
# (B, map side, iterations, calls timed)
SIZES = [(4, 32, 500, 5), (1, 64, 2000, 5), (32, 64, 2000, 3), (256, 64, 2000, 3)]
ALGORITHMS = ("rrt_star", "hrrt_star")


def _problems(B: int, S: int):
    """Random 10 %-occupied maps with start and goal in opposite corners, freed."""
    rng = np.random.default_rng(0)
    occ = rng.random((B, S, S)) < 0.1
    occ[:, 2, 2] = occ[:, S - 4, S - 4] = False
    start = np.tile([2.5, 2.5], (B, 1)).astype(np.float32)
    goal = np.tile([S - 3.5, S - 3.5], (B, 1)).astype(np.float32)
    # a heuristic that is high on the diagonal band, for HRRT*
    y, x = np.mgrid[:S, :S]
    heur = np.broadcast_to((np.abs(x - y) < S / 8).astype(np.float32), (B, S, S)).copy()
    return occ, start, goal, heur


def child(first: int) -> list[dict]:
    """One process's measurements of every program under both variants: per program, the
    variants compiled one after the other (variant ``first`` first, then alternating from
    program to program), then their calls interleaved, so the machine's load hits both alike."""
    import jax

    from rgm_jax.planner import PlannerConfig
    from rgm_jax.planner import batch as pb

    rows = []
    names = list(VARIANTS)
    for B, S, it, calls in SIZES:
        occ, start, goal, heur = _problems(B, S)
        keys = jax.random.split(jax.random.key(0), B)
        opt = np.full(B, float(S), np.float32)  # a stand-in optimum: only the hit targets use it
        for alg in ALGORITHMS:
            cfg = PlannerConfig(algorithm=alg, iterations=it)
            args = (occ, start, goal, heur if alg == "hrrt_star" else None, keys, opt)
            order = names if (first + len(rows)) % 2 == 0 else names[::-1]
            t = time.perf_counter()
            low = jax.jit(pb._core, static_argnames=("cfg",)).lower(*args, cfg=cfg)
            prog, row = {}, dict(program=f"{alg} B{B} {S}x{S} {it} it", calls=calls,
                                 lower_s=time.perf_counter() - t, compile_s={}, call_s={},
                                 digest={}, first=order[0])
            for v in order:  # compiler options given: each call compiles afresh
                t = time.perf_counter()
                prog[v] = low.compile(compiler_options=VARIANTS[v])
                row["compile_s"][v] = time.perf_counter() - t
                out = jax.block_until_ready(prog[v](*args))
                row["digest"][v] = hashlib.sha256(b"".join(
                    np.asarray(x).tobytes() for x in jax.tree.leaves(out))).hexdigest()[:16]
            ts = {v: [] for v in order}
            for _ in range(calls):
                for v in order:
                    t = time.perf_counter()
                    jax.block_until_ready(prog[v](*args))
                    ts[v].append(time.perf_counter() - t)
            row["call_s"] = {v: float(np.median(x)) for v, x in ts.items()}
            rows.append(row)
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child is not None:
        print(json.dumps(child(a.child)))
        return
    if a.rounds < 1:
        ap.error(f"--rounds {a.rounds}: must be at least 1")
    from rgm_jax import machine
    from rgm_jax.io_utils import write_json_atomic, write_text_atomic

    runs = []
    for r in range(a.rounds):
        out = subprocess.run([sys.executable, __file__, "--child", str(r % 2)], check=True,
                             capture_output=True, text=True).stdout
        runs.append(json.loads(out.splitlines()[-1]))
        print(f"round {r + 1}/{a.rounds}: done", file=sys.stderr, flush=True)
    base, alt = VARIANTS
    table = []
    for i in range(len(runs[0])):
        med = {v: {k: float(np.median([rnd[i][k][v] for rnd in runs]))
                   for k in ("compile_s", "call_s")} for v in VARIANTS}
        digests = {rnd[i]["digest"][v] for v in VARIANTS for rnd in runs}
        table.append(dict(program=runs[0][i]["program"], median=med,
                          same_results=len(digests) == 1,
                          compile_speedup=med[base]["compile_s"] / med[alt]["compile_s"],
                          call_speedup=med[base]["call_s"] / med[alt]["call_s"]))
    d = dict(date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
             rounds=a.rounds, variants=VARIANTS, programs=table, runs=runs,
             machine=machine.describe())
    write_json_atomic(a.out / "planner_codegen.json", d)
    lines = [f"# The planner's programs: XLA:CPU's defaults against {alt}\n",
             f"{d['date']}, {machine.one_line(d['machine'])}. `python "
             f"experiments/planner_codegen.py --rounds {a.rounds}`: n = {a.rounds} rounds, "
             "each one process that compiles every program both ways one after the other "
             "(alternating which goes first) and interleaves their calls; medians over rounds "
             "of the compile time and of each process's median call (3-5 calls). Speedup: the "
             f"defaults' time over {alt}'s (above 1: {alt} is faster). Same results: every "
             "output array bit for bit equal in every process of both variants.\n",
             f"| program | compile s, defaults | compile s, {alt} | compile speedup "
             f"| call s, defaults | call s, {alt} | call speedup | same results |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    for t in table:
        m = t["median"]
        lines.append(f"| {t['program']} | {m[base]['compile_s']:.2f} | {m[alt]['compile_s']:.2f} "
                     f"| {t['compile_speedup']:.2f}x | {m[base]['call_s']:.3g} "
                     f"| {m[alt]['call_s']:.3g} | {t['call_speedup']:.2f}x "
                     f"| {'yes' if t['same_results'] else 'NO'} |")
    write_text_atomic(a.out / "planner_codegen.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
