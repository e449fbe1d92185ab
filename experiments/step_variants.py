"""The train step as shipped against variants of it, timed side by side: what each change bought.

    python experiments/step_variants.py [--presets small,paper] [--batch 8] [--rounds 5]
        [--variants "autodiff BatchNorm,XLA defaults"]

A variant undoes one choice of the shipped step (``VARIANTS``: a ``ModelConfig`` change, other
compiler options, or both). Per preset, in one process: the step as ``train.train_step_jit``
compiles it and every variant, each compiled once; then ``--rounds`` rounds of one step of
each, in turn, from copies of the same state and batch, so the machine's drift hits all of
them alike; the medians and their ratios. Also each program's losses after one step from the
same state: a variant must not change the maths beyond float rounding (the tests check the
BatchNorm gradient in float64). Writes ``step_variants.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import sys
import time
from pathlib import Path

import numpy as np

from rgm_jax import machine

RESULTS = Path(__file__).parent / "results"

# name -> (ModelConfig fields to replace, compiler options; None: the shipped step's)
VARIANTS = {
    "autodiff BatchNorm": ({"bn_grad": "autodiff"}, None),
    "XLA defaults": ({}, {}),
    "direct stride-2 convs": ({"d_conv": "direct"}, None),
    "direct G resolution convs": ({"g_conv": "direct"}, None),
}
SHIPPED = "shipped"


def ab(name: str, B: int, rounds: int, variants: list[str]) -> dict:
    import jax
    import jax.numpy as jnp

    sys.path.insert(0, str(Path(__file__).parent))
    import bench_model

    from rgm_jax import train

    base = train.PRESETS[name]
    batch = {k: jnp.asarray(v) for k, v in bench_model._synthetic_batch(B, base.size).items()}
    st0 = train.init_state(jax.random.key(0), base)
    progs, states, compile_s = {}, {}, {}
    for label in [SHIPPED, *variants]:
        fields, opts = VARIANTS.get(label, ({}, None))
        st = st0.replace(config=dataclasses.replace(base, **fields))
        t = time.perf_counter()
        progs[label] = jax.jit(train.train_step).lower(st, batch).compile(
            compiler_options=train.step_compiler_options() if opts is None else opts)
        compile_s[label] = time.perf_counter() - t
        states[label] = st
    # one step of each first, waited for: the first call of a program pays for more than its
    # step, and a call not waited for would be timed as part of the next one
    first = {k: jax.block_until_ready(progs[k](states[k], batch)[1]) for k in progs}
    ts = {k: [] for k in progs}
    for _ in range(rounds):
        for k in ts:
            t = time.perf_counter()
            jax.block_until_ready(progs[k](states[k], batch))
            ts[k].append(time.perf_counter() - t)
    med = {k: float(np.median(v)) for k, v in ts.items()}
    losses = {k: {m: float(first[k][m]) for m in ("g_loss", "d1_loss", "d2_loss")} for k in first}
    return dict(preset=name, batch=B, rounds=rounds, step_s=med, step_times_s=ts,
                shipped_speedup={k: med[k] / med[SHIPPED] for k in variants},
                compile_s=compile_s, first_losses=losses,
                variants={k: dict(config=VARIANTS[k][0], compiler_options=VARIANTS[k][1])
                          for k in variants},
                shipped_compiler_options=train.step_compiler_options(),
                machine=machine.describe())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="small,paper")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--out", type=Path, default=RESULTS)
    a = ap.parse_args(argv)
    variants = [v.strip() for v in a.variants.split(",") if v.strip()]
    if unknown := [v for v in variants if v not in VARIANTS]:
        ap.error(f"--variants: unknown {unknown}; known: {list(VARIANTS)}")
    from rgm_jax.io_utils import write_json_atomic

    rows = [ab(p, a.batch, a.rounds, variants) for p in a.presets.split(",")]
    d = dict(date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), rows=rows)
    write_json_atomic(a.out / "step_variants.json", d)
    lines = ["# The train step as shipped against variants that undo one of its choices\n",
             f"{d['date']}, {machine.one_line(rows[0]['machine'])}. `python "
             "experiments/step_variants.py`: one process; per preset, every program compiled, "
             "then rounds of one step of each in turn from the same state; medians of n = "
             "rounds steps each. Speedup: the variant's step time over the shipped step's. "
             f"Shipped compiler options: `{rows[0]['shipped_compiler_options']}`.\n",
             "| preset | batch | program | what it changes | n | step s | shipped's speedup "
             "| compile s | first g / d1 / d2 loss |", "|---|---:|---|---|---:|---:|---:|---:|---|"]
    for r in rows:
        for k, s in r["step_s"].items():
            what = ("" if k == SHIPPED else
                    ", ".join([f"{f}={v!r}" for f, v in r["variants"][k]["config"].items()]
                              + ([f"compiler options {r['variants'][k]['compiler_options']}"]
                                 if r["variants"][k]["compiler_options"] is not None else [])))
            sp = "" if k == SHIPPED else f"{r['shipped_speedup'][k]:.2f}x"
            lo = r["first_losses"][k]
            lines.append(f"| {r['preset']} | {r['batch']} | {k} | {what} | {r['rounds']} "
                         f"| {s:.3g} | {sp} | {r['compile_s'][k]:.0f} "
                         f"| {lo['g_loss']:.6g} / {lo['d1_loss']:.6g} / {lo['d2_loss']:.6g} |")
    (a.out / "step_variants.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
