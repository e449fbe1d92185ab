"""The train step as shipped against variants of it, timed side by side: what each change bought.

    python experiments/model_bench/step_variants.py [--presets small,paper] [--batch 8] [--rounds 5]
        [--variants "autodiff BatchNorm,XLA defaults"] [--program train_step|generate]

A variant undoes one choice of the shipped step (``VARIANTS``: a ``ModelConfig`` change, other
compiler options, or both). Per preset, in one process: the step as ``train.train_step_jit``
compiles it and every variant, each compiled once; then ``--rounds`` rounds of one step of
each, in turn, from copies of the same state and batch, so the machine's drift hits all of
them alike; the medians and their ratios. Also each program's losses after one step from the
same state: a variant must not change the maths beyond float rounding (the tests check the
BatchNorm gradient in float64). ``--program generate`` times ``train.generate`` instead (the
generator's eval-mode forward pass: the heuristic that ``infer.predict`` and the planner read;
compiled with the step's options, as ``generate`` is), and checks the mean heuristic instead
of the losses. Writes ``step_variants.json`` and ``.md``.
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: model_bench, a package
from model_bench import harness  # noqa: E402

# name -> (ModelConfig fields to replace, compiler options; None: the shipped step's)
VARIANTS = {
    "autodiff BatchNorm": ({"bn_grad": "autodiff"}, None),
    "XLA defaults": ({}, {}),
    "direct stride-2 convs": ({"d_conv": "direct"}, None),
    "direct G resolution convs": ({"g_conv": "direct"}, None),
    "direct thin convs": ({"thin_conv": "direct"}, None),
}
SHIPPED = "shipped"


def ab(name: str, B: int, rounds: int, variants: list[str], program: str = "train_step"
       ) -> dict:
    import jax
    import jax.numpy as jnp

    from rgm_jax import train

    base = train.PRESETS[name]
    batch = {k: jnp.asarray(v) for k, v in harness.synthetic_batch(B, base.size).items()}
    st0 = train.init_state(jax.random.key(0), base)
    key = jax.random.key(1)
    progs, args, compile_s = {}, {}, {}
    for label in [SHIPPED, *variants]:
        fields, opts = VARIANTS.get(label, ({}, None))
        st = st0.replace(config=dataclasses.replace(base, **fields))
        t = time.perf_counter()
        # the functions unjitted, so that a variant's options replace the shipped ones (a
        # jitted function's own compiler options are merged into what ``compile`` is given)
        if program == "generate":
            args[label] = (st, batch["map"], batch["state"], key)
            lowered = jax.jit(train.generate.__wrapped__).lower(*args[label])
        else:
            args[label] = (st, batch)
            lowered = jax.jit(train.train_step).lower(st, batch)
        progs[label] = lowered.compile(
            compiler_options=train.step_compiler_options() if opts is None else opts)
        compile_s[label] = time.perf_counter() - t
    # one call of each first, waited for: the first call of a program pays for more than its
    # work, and a call not waited for would be timed as part of the next one
    first = {k: jax.block_until_ready(progs[k](*args[k])) for k in progs}
    ts, cpu = {k: [] for k in progs}, {k: [] for k in progs}
    for _ in range(rounds):
        for k in ts:
            t, c = time.perf_counter(), time.process_time()
            jax.block_until_ready(progs[k](*args[k]))
            ts[k].append(time.perf_counter() - t)
            cpu[k].append(time.process_time() - c)
    med = {k: float(np.median(v)) for k, v in ts.items()}
    med_cpu = {k: float(np.median(v)) for k, v in cpu.items()}
    # within a round the programs ran seconds apart: the ratio of each round's pair is less
    # exposed to the machine's drift over the run than the ratio of the medians
    paired = {k: float(np.median(np.divide(ts[k], ts[SHIPPED]))) for k in variants}
    if program == "generate":
        outputs = {k: {"mean_h": float(v.mean())} for k, v in first.items()}
    else:
        outputs = {k: {m: float(v[1][m]) for m in ("g_loss", "d1_loss", "d2_loss")}
                   for k, v in first.items()}
    return dict(preset=name, program=program, batch=B, rounds=rounds, step_s=med, step_times_s=ts,
                shipped_speedup={k: med[k] / med[SHIPPED] for k in variants},
                shipped_speedup_paired=paired, cpu_s=med_cpu, cpu_times_s=cpu,
                shipped_cpu_speedup={k: med_cpu[k] / med_cpu[SHIPPED] for k in variants},
                compile_s=compile_s, first_outputs=outputs,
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
    ap.add_argument("--program", choices=("train_step", "generate"), default="train_step")
    ap.add_argument("--out", type=Path, default=harness.RESULTS)
    a = ap.parse_args(argv)
    variants = [v.strip() for v in a.variants.split(",") if v.strip()]
    if unknown := [v for v in variants if v not in VARIANTS]:
        ap.error(f"--variants: unknown {unknown}; known: {list(VARIANTS)}")
    from rgm_jax.io_utils import write_json_atomic

    rows = [ab(p, a.batch, a.rounds, variants, a.program) for p in a.presets.split(",")]
    d = dict(date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), rows=rows)
    write_json_atomic(a.out / "step_variants.json", d)
    gen = a.program == "generate"
    title, out = (("`train.generate` (G's eval-mode forward pass)", "mean h") if gen else
                  ("The train step", "first g / d1 / d2 loss"))
    lines = [f"# {title} as shipped against variants that undo one of its choices\n",
             f"{d['date']}, {machine.one_line(rows[0]['machine'])}. `python "
             f"experiments/model_bench/step_variants.py{' --program generate' if gen else ''}`: "
             "one process; per preset, every program compiled, then rounds of one call of each in "
             "turn from the same state; medians of n = rounds calls each. Speedup: the "
             "variant's time over the shipped program's (of the medians; paired: the median of "
             "the rounds' ratios); CPU: the process's CPU seconds a call (both cores; less "
             "exposed than wall time to other loads taking turns on the cores, not to their "
             "sharing of caches and memory). "
             f"Shipped compiler options: `{rows[0]['shipped_compiler_options']}`.\n",
             f"| preset | batch | program | what it changes | n | {'call' if gen else 'step'} s "
             f"| shipped's speedup | paired | CPU s | CPU speedup | compile s | {out} |",
             "|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        for k, s in r["step_s"].items():
            what = ("" if k == SHIPPED else
                    ", ".join([f"{f}={v!r}" for f, v in r["variants"][k]["config"].items()]
                              + ([f"compiler options {r['variants'][k]['compiler_options']}"]
                                 if r["variants"][k]["compiler_options"] is not None else [])))
            sp, pa, cs = ("", "", "") if k == SHIPPED else (
                f"{r[f][k]:.2f}x" for f in ("shipped_speedup", "shipped_speedup_paired",
                                            "shipped_cpu_speedup"))
            o = " / ".join(f"{v:.6g}" for v in r["first_outputs"][k].values())
            lines.append(f"| {r['preset']} | {r['batch']} | {k} | {what} | {r['rounds']} "
                         f"| {s:.3g} | {sp} | {pa} | {r['cpu_s'][k]:.3g} | {cs} "
                         f"| {r['compile_s'][k]:.0f} | {o} |")
    (a.out / "step_variants.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
