"""Benchmark the model presets' train step: params, FLOPs, compile and step time, memory, sweeps.

    python experiments/model_bench/bench_model.py [--presets tiny,small,paper] [--batch 8]
        [--steps 5] [--sweep-k 4] [--no-sweep-for paper] [--quick] [--out experiments/results]

Each preset runs in a fresh subprocess (``--one PRESET``, printing one JSON line), so its peak
RSS (``ru_maxrss`` is monotone) and device memory are its own. Per preset: G/D1/D2 parameters;
XLA's cost analysis of the compiled ``train_step_jit``; lower + compile time; the median step
time after one warm-up; the FLOP rate against a float32 2048^2 ``jnp.dot`` in the same process;
a K-member ``sweep_step`` (K ``lr_g`` values) against K sequential steps of the same members
(timed alternately with the members strategy; skipped for
``--no-sweep-for`` and when one step takes over ``--sweep-max-step-s``); and, when torch is
installed (``--torch``), the PyTorch peer's step in a process of its own, as
``speedup_vs_torch`` = JAX samples/s over PyTorch's. Synthetic batch.
Writes ``model_bench.json`` and ``.md`` (``--quick``: to a temp folder unless ``--out``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rgm_jax import machine

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: model_bench, a package
from model_bench import harness  # noqa: E402

MARK = "MODEL_BENCH_JSON "  # the child's result line on stdout
MATMUL_N = 2048


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KB on Linux


def _memory_stats(dev) -> dict | None:
    ms = dev.memory_stats()  # None on CPU
    return {k: int(v) for k, v in ms.items()} if ms else None


def _matmul_rate(reps: int) -> dict:
    """The reference: a jitted float32 ``jnp.dot`` of two n x n matrices (2 n^3 FLOPs)."""
    import jax
    import jax.numpy as jnp

    ka, kb = jax.random.split(jax.random.key(0))
    a = jax.random.normal(ka, (MATMUL_N, MATMUL_N), jnp.float32)
    b = jax.random.normal(kb, (MATMUL_N, MATMUL_N), jnp.float32)
    dot = jax.jit(jnp.dot)
    ts = []
    for _ in range(reps + 1):  # the first one compiles and warms up
        t = time.perf_counter()
        dot(a, b).block_until_ready()
        ts.append(time.perf_counter() - t)
    t = float(np.median(ts[1:]))
    return dict(n=MATMUL_N, median_s=t, flops_per_s=2 * MATMUL_N**3 / t)


def bench_one(name: str, a) -> dict:
    """The child process's work on one preset: the single step, then (unless skipped) the
    K-member sweep against K sequential single steps."""
    import jax
    import jax.numpy as jnp

    from rgm_jax import train

    dev, B, K = jax.devices()[0], a.batch, a.sweep_k
    mm = _matmul_rate(3 if a.quick else 10)
    rss0 = _peak_rss_mb()
    cfg = train.PRESETS[name]
    batch = {k: jnp.asarray(v) for k, v in harness.synthetic_batch(B, cfg.size).items()}
    t0 = time.perf_counter()
    state = jax.block_until_ready(train.init_state(jax.random.key(0), cfg))
    init_s = time.perf_counter() - t0  # compile (unoptimised, train._init_state_jit) and run
    params = {n: train.param_count(getattr(state, f"{n}_params")) for n in ("g", "d1", "d2")}
    r = harness.compile_and_time(train.train_step_jit, state, batch, a.steps)  # donates state
    step_s = r["step_s"]
    rate = r["flops_per_step"] / step_s if r["flops_per_step"] else None
    r = dict(
        preset=name,
        config=cfg.to_json(),
        batch=B,
        params=dict(params, total=sum(params.values())),
        init_s=init_s,
        **r,
        samples_per_s=B / step_s,
        achieved_flops_per_s=rate,
        matmul=mm,
        achieved_over_matmul=rate / mm["flops_per_s"] if rate else None,
        peak_rss_mb_before=rss0,  # the interpreter, jax and the matmul reference alone
        peak_rss_mb_single=_peak_rss_mb(),
        memory_stats_single=_memory_stats(dev),
    )
    why = None
    if name in a.no_sweep_for.split(","):
        why = "skipped: --no-sweep-for"
    elif K < 2:
        why = "skipped: --sweep-k < 2"
    elif step_s > a.sweep_max_step_s:
        why = f"skipped: single step {step_s:.1f} s > {a.sweep_max_step_s:g} s"
    if why:
        r["sweep"] = dict(k=K, status=why)
    else:
        hypers, by = harness.time_sweep_strategies(cfg, batch, K, a.steps)
        seq = K * B / by.pop("sequential")["step_s"]
        default = train.sweep_strategy()
        r["sweep"] = dict(k=K, status="ok", strategy=default, lr_g=[float(x) for x in hypers.lr_g],
                          **by[default])
        r["sweep"].update(
            samples_per_s=K * B / by[default]["step_s"], sequential_samples_per_s=seq,
            sweep_over_sequential=K * B / by[default]["step_s"] / seq,
            strategies={n: dict(step_s=v["step_s"], samples_per_s=K * B / v["step_s"],
                                over_sequential=K * B / v["step_s"] / seq)
                        for n, v in by.items()},
        )
    r["peak_rss_mb"] = _peak_rss_mb()
    r["memory_stats"] = _memory_stats(dev)
    r["machine"] = machine.describe()
    return r


def bench_torch(name: str, a) -> dict:
    """The PyTorch peer's step on the same preset and batch
    (``experiments/model_bench/torch_peer.py``), in a child process of its own, so the two
    frameworks never share a thread pool."""
    import torch

    from model_bench import torch_peer
    from rgm_jax import train

    cfg = train.PRESETS[name]
    ts = torch_peer.time_step(cfg, train.Hyper(), a.batch, a.steps, warmup=1)
    step_s = float(np.median(ts))
    return dict(torch=torch.__version__, threads=torch.get_num_threads(),
                params=torch_peer.param_counts(cfg), step_s=step_s, step_times_s=ts,
                samples_per_s=a.batch / step_s, peak_rss_mb=_peak_rss_mb())


def _child(argv: list[str], flag: str, preset: str) -> dict:
    cmd = [sys.executable, __file__, *argv, flag, preset]
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)  # stderr passes through
    got = [x[len(MARK) :] for x in proc.stdout.splitlines() if x.startswith(MARK)]
    return json.loads(got[-1]) if got else dict(error=f"child exit {proc.returncode}")


def _torch_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("torch") is not None


def _f(v, fmt="{:.3g}", scale=1.0) -> str:
    return "n/a" if v is None else fmt.format(v * scale)


def write_md(path: Path, d: dict) -> None:
    rows = [r for r in d["presets"].values() if "error" not in r]
    m = rows[0]["machine"] if rows else {}
    lines = [
        "# Model train-step speed\n",
        f"{d['date']}, {machine.one_line(m)};"
        f" batch {d['batch']}, median of {d['steps']} steps after a warm-up, a process per preset."
        f" FLOPs: XLA cost analysis; matmul: float32 {MATMUL_N}^2 `jnp.dot`; seq: the same K"
        " members as separate states, a `train_step_jit` each, timed alternately with the"
        " members strategy\n",
        "| preset | params G / D1 / D2 | GFLOP/step | compile s | step s | samples/s | peak RSS "
        "MB | XLA temp MB | GFLOP/s | matmul GFLOP/s | / matmul | sweep K | sweep samples/s | "
        "sweep / seq |",
        "|---|---|" + "---:|" * 12,
    ]
    for r in rows:
        p, sw = r["params"], r["sweep"]
        ok = sw["status"] == "ok"
        who = sw.get("strategy", "vmap")
        if who == "members" and "workers" in sw:
            who += f", {sw['workers']} threads"
        sweep = (f"{sw['samples_per_s']:.3g} | {sw['sweep_over_sequential']:.2f}x "
                 f"({who})") if ok else None
        lines.append(
            f"| {r['preset']} | {p['g']:,} / {p['d1']:,} / {p['d2']:,} "
            f"| {_f(r['flops_per_step'], '{:.3f}', 1e-9)} | {r['compile']['total_s']:.1f} "
            f"| {r['step_s']:.3g} | {r['samples_per_s']:.3g} | {r['peak_rss_mb']:.0f} "
            f"| {_f(r['xla_memory'].get('temp_size_in_bytes'), '{:.0f}', 2**-20)} "
            f"| {_f(r['achieved_flops_per_s'], '{:.3g}', 1e-9)} "
            f"| {r['matmul']['flops_per_s'] * 1e-9:.0f} "
            f"| {_f(r['achieved_over_matmul'], '{:.1%}')} | {sw['k']} "
            f"| {sweep or 'n/a | ' + sw['status']} |"
        )
    strat = [f"{r['preset']}: " + ", ".join(f"{n} {v['over_sequential']:.2f}x"
                                           for n, v in r["sweep"]["strategies"].items())
             for r in rows if "strategies" in r["sweep"]]
    peer = [r for r in rows if "speedup_vs_torch" in r]
    if peer:
        lines += ["\nThe PyTorch peer (`experiments/model_bench/torch_peer.py`: the same networks, "
                  "losses and optimizer steps; same batch, median of the same number of steps "
                  "after a warm-up, a process of its own):\n",
                  "| preset | torch | threads | params G / D1 / D2 equal | step s | samples/s "
                  "| JAX / torch samples/s |", "|---|---|---:|---|---:|---:|---:|"]
        for r in peer:
            t = r["torch"]
            same = all(t["params"][n] == r["params"][n] for n in ("g", "d1", "d2"))
            lines.append(f"| {r['preset']} | {t['torch']} | {t['threads']} | "
                         f"{'yes' if same else 'NO: ' + str(t['params'])} | {t['step_s']:.3g} "
                         f"| {t['samples_per_s']:.3g} | {r['speedup_vs_torch']:.2f}x |")
    if strat:
        lines.append("\nSweep strategies, K members' samples/s over K sequential steps' "
                     "(`train.sweep_strategy` picks the default by backend): " + "; ".join(strat))
    lines += [f"\n{n}: {r['error']}" for n, r in d["presets"].items() if "error" in r]
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", help="comma-separated (default: tiny,small,paper; quick: tiny)")
    ap.add_argument("--batch", type=int, help="default 8 (quick: 2)")
    ap.add_argument("--steps", type=int, help="timed steps after one warm-up (default 5; quick 2)")
    ap.add_argument("--sweep-k", type=int, help="sweep members (default 4; quick 2)")
    ap.add_argument("--no-sweep-for", default="", help="comma-separated presets without a sweep")
    ap.add_argument("--sweep-max-step-s", type=float, default=5.0,
                    help="no sweep for a preset whose single step takes longer (default 5)")
    ap.add_argument("--quick", action="store_true", help="smoke run: tiny, batch 2, 2 steps")
    ap.add_argument("--out", type=Path, help="default experiments/results (quick: a temp dir)")
    ap.add_argument("--torch", choices=("auto", "yes", "no"), default="auto",
                    help="time the PyTorch peer too (auto: when torch is installed; "
                         "pip install -e '.[bench-torch]')")
    ap.add_argument("--one", metavar="PRESET", help=argparse.SUPPRESS)  # the child process
    ap.add_argument("--one-torch", metavar="PRESET", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    q = a.quick
    a.batch, a.steps = a.batch or (2 if q else 8), a.steps or (2 if q else 5)
    a.sweep_k = a.sweep_k if a.sweep_k is not None else (2 if q else 4)
    if a.one:
        print(MARK + json.dumps(bench_one(a.one, a)), flush=True)
        return
    if a.one_torch:
        print(MARK + json.dumps(bench_torch(a.one_torch, a)), flush=True)
        return
    torch = a.torch == "yes" or (a.torch == "auto" and _torch_available())
    from rgm_jax.io_utils import write_json_atomic

    presets = (a.presets or ("tiny" if q else "tiny,small,paper")).split(",")
    out = a.out or (Path(tempfile.gettempdir(), "rgm_model_bench") if q else harness.RESULTS)
    t0, load0, res = time.perf_counter(), os.getloadavg(), {}
    for p in presets:  # a fresh process each: its own peak RSS and device memory
        print(f"[bench_model] {p} ...", file=sys.stderr, flush=True)
        res[p] = _child(argv, "--one", p)
        if torch and "error" not in res[p]:
            print(f"[bench_model] {p}, PyTorch peer ...", file=sys.stderr, flush=True)
            t = res[p]["torch"] = _child(argv, "--one-torch", p)
            if "error" not in t:
                res[p]["speedup_vs_torch"] = res[p]["samples_per_s"] / t["samples_per_s"]
    d = dict(date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"))
    d.update({k: getattr(a, k) for k in ("batch", "steps", "sweep_k", "quick")})
    # the load average before the first preset: other work on the machine skews the timings
    d.update(loadavg_1_5_15_at_start=load0, total_wall_s=time.perf_counter() - t0, presets=res)
    write_json_atomic(out / "model_bench.json", d)
    write_md(out / "model_bench.md", d)
    print((out / "model_bench.md").read_text())
    print(f"wrote {out}/model_bench.json, model_bench.md in {d['total_wall_s']:.0f} s")


if __name__ == "__main__":
    main()
