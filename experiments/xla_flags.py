"""The train step compiled with and without per-program XLA options, timed side by side.

    python experiments/xla_flags.py [--presets small,paper] [--batch 8] [--rounds 5]

Per preset, in one process: ``train.train_step`` jitted twice, once with the options
``train.STEP_COMPILER_OPTIONS`` (what every jit of the step is compiled with) and once with
none (XLA's defaults), each compiled once; then ``--rounds`` rounds of one step of each,
alternating, from copies of the same state and batch, so the machine's drift hits both
alike. Also the two programs' losses after one step from the same state (the options must not
change the maths beyond float rounding). Writes ``xla_flags.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path

import numpy as np

from rgm_jax import machine

RESULTS = Path(__file__).parent / "results"


def ab(name: str, B: int, rounds: int) -> dict:
    import jax
    import jax.numpy as jnp

    sys.path.insert(0, str(Path(__file__).parent))
    import bench_model

    from rgm_jax import train

    cfg = train.PRESETS[name]
    batch = {k: jnp.asarray(v) for k, v in bench_model._synthetic_batch(B, cfg.size).items()}
    st0 = train.init_state(jax.random.key(0), cfg)
    opts = train.step_compiler_options()
    progs = {}
    for label, o in (("options", opts), ("xla defaults", {})):
        t = time.perf_counter()
        progs[label] = jax.jit(train.train_step).lower(st0, batch).compile(compiler_options=o)
        progs[label + " compile_s"] = time.perf_counter() - t
    first = {k: progs[k](st0, batch)[1] for k in ("options", "xla defaults")}
    ts = {"options": [], "xla defaults": []}
    for _ in range(rounds):
        for k in ts:
            t = time.perf_counter()
            jax.block_until_ready(progs[k](st0, batch))
            ts[k].append(time.perf_counter() - t)
    med = {k: float(np.median(v)) for k, v in ts.items()}
    losses = {k: {m: float(first[k][m]) for m in ("g_loss", "d1_loss", "d2_loss")} for k in first}
    return dict(preset=name, batch=B, rounds=rounds, options=opts, step_s=med, step_times_s=ts,
                speedup=med["xla defaults"] / med["options"],
                compile_s={k: progs[k + " compile_s"] for k in ts}, first_losses=losses,
                machine=machine.describe())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="small,paper")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", type=Path, default=RESULTS)
    a = ap.parse_args(argv)
    from rgm_jax.io_utils import write_json_atomic

    rows = [ab(p, a.batch, a.rounds) for p in a.presets.split(",")]
    d = dict(date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), rows=rows)
    write_json_atomic(a.out / "xla_flags.json", d)
    lines = ["# The train step with and without its XLA options\n",
             f"{d['date']}, {machine.one_line(rows[0]['machine'])}. `python "
             "experiments/xla_flags.py`: one process per run, both programs compiled, then "
             "alternating steps from the same state; medians of n = rounds steps each.\n",
             "| preset | batch | options | n | step s, options | step s, XLA defaults | "
             "speedup | compile s (options / defaults) | first g / d1 / d2 loss, options | "
             "same, defaults |", "|---|---:|---|---:|---:|---:|---:|---|---|---|"]
    for r in rows:
        lo, ld = r["first_losses"]["options"], r["first_losses"]["xla defaults"]
        lines.append(
            f"| {r['preset']} | {r['batch']} | `{r['options']}` | {r['rounds']} "
            f"| {r['step_s']['options']:.3g} | {r['step_s']['xla defaults']:.3g} "
            f"| {r['speedup']:.2f}x | {r['compile_s']['options']:.0f} / "
            f"{r['compile_s']['xla defaults']:.0f} "
            f"| {lo['g_loss']:.6g} / {lo['d1_loss']:.6g} / {lo['d2_loss']:.6g} "
            f"| {ld['g_loss']:.6g} / {ld['d1_loss']:.6g} / {ld['d2_loss']:.6g} |")
    (a.out / "xla_flags.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
