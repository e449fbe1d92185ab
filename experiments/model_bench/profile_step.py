"""Where XLA spends a model preset's train step: a per-op profile of ``train.train_step_jit``.

    python experiments/model_bench/profile_step.py [--presets tiny,small,paper] [--batch 8]
        [--steps 3] [--out experiments/results]

Per preset (each in a process of its own): compile, one warm-up step, then ``--steps`` steps
under ``jax.profiler.trace``. On XLA:CPU every executed thunk (a convolution, a dot, a fusion,
a copy) is one event of the trace; each is matched to its instruction in the compiled HLO,
whose ``op_name`` metadata says which network, which layer and which direction (``jvp(...)``:
the forward pass under the gradient, ``transpose(jvp(...))``: the backward pass) it came from.
Thunk time is summed per class; thunks may overlap on the CPU's threads, so shares are of the
summed thunk time, and ``wall_s`` is the step's wall time for scale. The step is compiled with
``train.STEP_COMPILER_OPTIONS`` (``--xla-defaults``: without). A thunk's event can end before
its work does (XLA:CPU's own convolutions hand work to the thread pool), so where the summed
thunk time is well below the wall time the shares undercount such thunks. Writes
``profile_step.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import collections
import datetime
import glob
import gzip
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rgm_jax import machine

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: model_bench, a package
from model_bench import harness  # noqa: E402

MARK = "PROFILE_STEP_JSON "

# (pattern in op_name, layer class), first match wins; the generator's and discriminators'
# module names (models/generator.py, models/discriminator.py)
LAYERS = [
    (r"attn", "attention"),
    (r"BatchNorm", "BatchNorm (every block's)"),
    (r"gru\d", "conv GRUs (gates, candidate conv)"),
    (r"(dec_|resize|/out/)", "decoder convs"),
    (r"(enc_|res_)", "encoder and residual convs"),
    (r"(cblr|logit)", "discriminator convs"),
    (r"(threefry|random|uniform)", "noise and keys"),
]


def _instructions(hlo: str) -> dict[str, dict]:
    """Instruction name -> opcode, ``op_name`` (for a fusion without its own: the most common
    one inside its fused computation) in the compiled HLO text."""
    comps, cur = {}, None
    for line in hlo.splitlines():
        if m := re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line):
            cur = comps.setdefault(m.group(1), [])
        elif cur is not None and (m := re.match(r"\s*(?:ROOT )?%?([\w.\-]+) = \S+ ([\w\-]+)\(",
                                                line)):
            op = re.search(r'op_name="([^"]*)"', line)
            calls = re.search(r"calls=%?([\w.\-]+)", line)
            cur.append((m.group(1), m.group(2), op.group(1) if op else None,
                        calls.group(1) if calls else None))
    out = {}
    for body in comps.values():
        for name, opcode, op, calls in body:
            if op is None and calls in comps:
                inner = collections.Counter(o for _, _, o, _ in comps[calls] if o)
                op = inner.most_common(1)[0][0] if inner else None
            out[name] = dict(opcode=opcode, op_name=op or "")
    return out


def classify(name: str, ins: dict | None) -> dict:
    """One thunk's network, direction, layer and op kind."""
    op = (ins or {}).get("op_name", "")
    net = ("G" if "Generator" in op else "D" if "Discriminator" in op
           else "other (losses, Adam, clipping, noise)")
    direction = ("backward" if "transpose(jvp(" in op else "forward under grad" if "jvp(" in op
                 else "no gradient")
    layer = next((c for p, c in LAYERS if re.search(p, op)), "other")
    opcode = (ins or {}).get("opcode", "?")
    kind = ("YNNPACK fusion" if name.startswith("ynn_fusion") else
            "convolution" if opcode == "convolution" else
            "dot" if opcode == "dot" else
            "copy / transpose" if opcode in ("copy", "transpose") or "transpose" in name
            or "copy_fusion" in name else
            "fusion (XLA loop)" if opcode == "fusion" else opcode)
    return dict(net=net, direction=direction, layer=layer, kind=kind)


def profile_one(name: str, a) -> dict:
    import jax
    import jax.numpy as jnp

    from rgm_jax import train

    cfg = train.PRESETS[name]
    batch = {k: jnp.asarray(v) for k, v in harness.synthetic_batch(a.batch, cfg.size).items()}
    state = train.init_state(jax.random.key(0), cfg)
    opts = {} if a.xla_defaults else train.step_compiler_options()
    compiled = jax.jit(train.train_step).lower(state, batch).compile(compiler_options=opts)
    ins = _instructions(compiled.as_text())
    state, m = compiled(state, batch)
    jax.block_until_ready((state, m))
    tmp = tempfile.mkdtemp(prefix="rgm-profile-")
    walls = []
    with jax.profiler.trace(tmp, create_perfetto_trace=True):
        for _ in range(a.steps):
            t = time.perf_counter()
            state, m = compiled(state, batch)
            jax.block_until_ready((state, m))
            walls.append(time.perf_counter() - t)
    trace = glob.glob(f"{tmp}/**/perfetto_trace.json.gz", recursive=True)
    events = json.load(gzip.open(trace[0]))
    events = events["traceEvents"] if isinstance(events, dict) else events
    per = collections.defaultdict(lambda: [0.0, 0])  # thunk name -> [us, count]
    for e in events:
        if e.get("ph") == "X" and e.get("name") in ins:
            per[e["name"]][0] += e.get("dur", 0.0)
            per[e["name"]][1] += 1
    total_us = sum(v[0] for v in per.values())
    by = {k: collections.Counter() for k in ("net_direction", "layer", "kind")}
    rows = []
    for n, (us, count) in per.items():
        c = classify(n, ins[n])
        by["net_direction"][f"{c['net']}, {c['direction']}"] += us
        by["layer"][c["layer"]] += us
        by["kind"][c["kind"]] += us
        rows.append(dict(thunk=n, us_per_step=us / a.steps, share=us / total_us,
                         calls_per_step=count / a.steps, op_name=ins[n]["op_name"], **c))
    rows.sort(key=lambda r: -r["us_per_step"])
    shares = {k: {n: us / total_us for n, us in v.most_common()} for k, v in by.items()}
    return dict(preset=name, batch=a.batch, steps=a.steps, compiler_options=opts,
                wall_s=sorted(walls)[len(walls) // 2],
                thunk_s_per_step=total_us * 1e-6 / a.steps, thunks=len(per),
                shares=shares, top=rows[: a.top], machine=machine.describe())


def write_md(path: Path, d: dict) -> None:
    lines = ["# Where the train step's time goes (XLA thunk profile)\n",
             f"{d['date']}. `python experiments/model_bench/profile_step.py`; per preset: batch, "
             "median wall time of the profiled steps, summed thunk time per step (thunks can "
             "overlap on the CPU's threads), shares of the summed thunk time. One process per "
             "preset; n = the profiled steps.\n"]
    for r in d["presets"].values():
        if "error" in r:
            lines.append(f"\n{r.get('preset', '?')}: {r['error']}")
            continue
        lines.append(f"\n## {r['preset']}\n\n{machine.one_line(r['machine'])}; batch "
                     f"{r['batch']}, n = {r['steps']} steps; wall {r['wall_s']:.3g} s a step, "
                     f"thunks {r['thunk_s_per_step']:.3g} s a step ({r['thunks']} distinct).\n")
        for k, title in (("net_direction", "network, direction"), ("layer", "layer"),
                         ("kind", "op kind")):
            lines += [f"| {title} | share |", "|---|---:|"]
            lines += [f"| {n} | {s:.1%} |" for n, s in r["shares"][k].items() if s >= 0.005]
            lines.append("")
        lines += ["| thunk | ms / step | share | kind | op_name |", "|---|---:|---:|---|---|"]
        lines += [f"| {t['thunk']} | {t['us_per_step'] / 1e3:.2f} | {t['share']:.1%} | "
                  f"{t['kind']} | `{t['op_name'][:110]}` |" for t in r["top"]]
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="tiny,small,paper")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=3, help="profiled steps after a warm-up")
    ap.add_argument("--top", type=int, default=15, help="thunks listed one by one")
    ap.add_argument("--out", type=Path, default=harness.RESULTS)
    ap.add_argument("--xla-defaults", action="store_true",
                    help="compile without train.STEP_COMPILER_OPTIONS (writes "
                         "profile_step_xla_defaults.*)")
    ap.add_argument("--one", help=argparse.SUPPRESS)  # the child process
    a = ap.parse_args(argv)
    if a.one:
        print(MARK + json.dumps(profile_one(a.one, a)), flush=True)
        return
    from rgm_jax.io_utils import write_json_atomic

    res = {}
    for p in a.presets.split(","):
        print(f"[profile_step] {p} ...", file=sys.stderr, flush=True)
        proc = subprocess.run([sys.executable, __file__, *argv, "--one", p],
                              stdout=subprocess.PIPE, text=True)
        got = [x[len(MARK):] for x in proc.stdout.splitlines() if x.startswith(MARK)]
        res[p] = json.loads(got[-1]) if got else dict(preset=p,
                                                      error=f"child exit {proc.returncode}")
    d = dict(date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
             presets=res)
    stem = "profile_step_xla_defaults" if a.xla_defaults else "profile_step"
    write_json_atomic(a.out / f"{stem}.json", d)
    write_md(a.out / f"{stem}.md", d)
    print((a.out / f"{stem}.md").read_text())


if __name__ == "__main__":
    main()
