"""Data-parallel scaling, simulated on one CPU: train-step samples/s and planner iterations/s
against the number of XLA devices, and what the paper preset needs per device.

Each device count runs in its own process with ``--xla_force_host_platform_device_count=n``:
the n "devices" are thread pools sharing this machine's cores, so this measures the sharded
code path and its overheads, not the speed of n real accelerators. The paper preset's memory
per device is XLA's own accounting (``compiled.memory_analysis()``) of the single-device step
at the per-device batch a data-parallel run gives each device (parameters and optimizer state
replicated, activations split), compiled for the CPU; a GPU compile differs in its temporaries.

    python experiments/bench_devices.py [--devices 1,2,4] [--preset small] [--steps 5]

Writes experiments/results/devices.{json,md}.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from rgm_jax import machine

HERE = Path(__file__).parent


def child(n: int, preset: str, batch: int, steps: int) -> dict:
    import jax
    import numpy as np

    from rgm_jax import train
    from rgm_jax.planner import PlannerConfig, plan_batch
    from rgm_jax.train import distributed

    assert len(jax.devices()) == n, jax.devices()
    cfg = train.PRESETS[preset]
    rng = np.random.default_rng(0)
    s = cfg.size
    b = dict(map=(rng.random((batch, s, s, 1)) > 0.8).astype(np.float32),
             state=(rng.random((batch, s, s, 2)) > 0.98).astype(np.float32),
             heuristic=(rng.random((batch, s, s, 1)) > 0.7).astype(np.float32))
    mesh = distributed.data_mesh(n)
    step = distributed.sharded_step(mesh)
    state, bb = distributed.put(train.init_state(jax.random.key(0), cfg,
                                                 train.HYPER_PRESETS[preset]), b, mesh)
    t = time.perf_counter()
    state, m = step(state, bb)
    jax.block_until_ready(m)
    compile_s = time.perf_counter() - t
    times = []
    for _ in range(steps):
        t = time.perf_counter()
        state, m = step(state, bb)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t)
    step_s = float(np.median(times))

    B = 64
    occ = rng.random((B, 64, 64)) < 0.1
    occ[:, 30:34, 2:6] = occ[:, 30:34, 58:62] = False
    st, gl = np.tile([3.5, 32.5], (B, 1)), np.tile([60.5, 32.5], (B, 1))
    pc = PlannerConfig(iterations=1000, max_nodes=1024, keep_tree=False, max_path=2)
    keys = jax.random.split(jax.random.key(1), B)
    jax.block_until_ready(plan_batch(occ, st, gl, None, keys, pc, devices=n))
    pt = []
    for _ in range(3):
        t = time.perf_counter()
        jax.block_until_ready(plan_batch(occ, st, gl, None, keys, pc, devices=n))
        pt.append(time.perf_counter() - t)
    return dict(devices=n, preset=preset, global_batch=batch, compile_s=compile_s,
                step_s=step_s, samples_per_s=batch / step_s,
                planner_problems=B, planner_iterations=pc.iterations,
                planner_it_per_s=B * pc.iterations / float(np.median(pt)))


def paper_memory(per_device_batches, preset: str = "paper") -> list[dict]:
    import jax
    import numpy as np

    from rgm_jax import train

    cfg = train.PRESETS[preset]
    like = jax.eval_shape(lambda k: train.init_state(k, cfg, train.HYPER_PRESETS[preset]),
                          jax.random.key(0))
    n_state = sum(int(np.prod(x.shape)) * x.dtype.itemsize for x in jax.tree.leaves(like)
                  if hasattr(x, "dtype") and not jax.dtypes.issubdtype(x.dtype,
                                                                       jax.dtypes.prng_key))
    out = []
    for b in per_device_batches:
        s = cfg.size
        batch = {k: jax.ShapeDtypeStruct((b, s, s, c), np.float32)
                 for k, c in (("map", 1), ("state", 2), ("heuristic", 1))}
        t = time.perf_counter()
        ma = train.guarded_step_jit.lower(like, batch).compile().memory_analysis()
        out.append(dict(per_device_batch=b, compile_s=time.perf_counter() - t,
                        state_mb=n_state / 2**20,
                        argument_mb=ma.argument_size_in_bytes / 2**20,
                        output_mb=ma.output_size_in_bytes / 2**20,
                        temp_mb=ma.temp_size_in_bytes / 2**20,
                        alias_mb=ma.alias_size_in_bytes / 2**20))
        # donated state: arguments and outputs alias, so a device holds about args + temps
        out[-1]["device_mb"] = out[-1]["argument_mb"] + out[-1]["temp_mb"] + max(
            0.0, out[-1]["output_mb"] - out[-1]["alias_mb"])
    return out


def write_md(path: Path, d: dict) -> None:
    base = d["runs"][0]
    lines = [
        "# Data-parallel scaling on forced host devices (a CPU simulation)", "",
        f"{machine.one_line(d['machine'])}; {d['date']}. Each row is a process with "
        "`--xla_force_host_platform_device_count=n`: n XLA devices sharing the same "
        f"{d['cores']} cores, so this shows the sharded path and its overhead, not n real "
        "accelerators. Train step: the same `guarded_train_step` jitted with the batch "
        f"sharded along `data`, preset `{d['preset']}`, global batch {d['batch']}, median of "
        f"{d['steps']} steps after the compile. Planner: `plan_batch(devices=n)`, 64 problems "
        "x 1000 RRT* iterations, median of 3.", "",
        "| devices | train samples/s | vs 1 device | step s | compile s | planner it/s | vs 1 "
        "device |", "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in d["runs"]:
        lines.append(f"| {r['devices']} | {r['samples_per_s']:.2f} | "
                     f"{r['samples_per_s'] / base['samples_per_s']:.2f}x | {r['step_s']:.3f} | "
                     f"{r['compile_s']:.1f} | {r['planner_it_per_s']:.0f} | "
                     f"{r['planner_it_per_s'] / base['planner_it_per_s']:.2f}x |")
    lines += ["", "## The paper preset per device", "",
              "XLA's memory analysis of the single-device step (CPU compile) at the batch each "
              "device gets; the state (params, BatchNorm statistics, three Adam states) is "
              "replicated, so every device holds all of it. Device MB = arguments + temporaries "
              "(+ outputs not aliased to the donated state).", "",
              "| per-device batch | state MB | arguments MB | temporaries MB | device MB |",
              "| ---: | ---: | ---: | ---: | ---: |"]
    for r in d["paper_memory"]:
        lines.append(f"| {r['per_device_batch']} | {r['state_mb']:.0f} | "
                     f"{r['argument_mb']:.0f} | {r['temp_mb']:.0f} | {r['device_mb']:.0f} |")
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--devices", default="1,2,4")
    ap.add_argument("--preset", default="small")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--paper-batches", default="4,32")
    ap.add_argument("--out", default=str(HERE / "results"))
    ap.add_argument("--child", type=int)
    ap.add_argument("--memory", action="store_true")
    ap.add_argument("--memory-preset", default="paper", help="(a smaller one to smoke-test)")
    a = ap.parse_args(argv)
    if a.child:
        print(json.dumps(child(a.child, a.preset, a.batch, a.steps)))
        return
    if a.memory:
        print(json.dumps(paper_memory([int(b) for b in a.paper_batches.split(",")],
                                      a.memory_preset)))
        return

    def sub(*args, n=1):
        env = dict(os.environ, JAX_PLATFORMS="cpu",
                   XLA_FLAGS=f"--xla_force_host_platform_device_count={n}")
        r = subprocess.run([sys.executable, __file__, *args], env=env, capture_output=True,
                           text=True, check=False)
        if r.returncode:
            raise SystemExit(r.stderr[-3000:])
        return json.loads(r.stdout.strip().splitlines()[-1])

    runs = [sub("--child", n, "--preset", a.preset, "--batch", str(a.batch), "--steps",
                str(a.steps), n=int(n)) for n in a.devices.split(",")]
    mem = sub("--memory", "--paper-batches", a.paper_batches) if a.paper_batches else []

    d = dict(date=datetime.datetime.now().isoformat(timespec="seconds"),
             machine=machine.describe(),
             cores=len(os.sched_getaffinity(0)), preset=a.preset, batch=a.batch,
             steps=a.steps, runs=runs, paper_memory=mem)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    from rgm_jax.io_utils import write_json_atomic

    write_json_atomic(out / "devices.json", d)
    write_md(out / "devices.md", d)
    print((out / "devices.md").read_text())


if __name__ == "__main__":
    main()
