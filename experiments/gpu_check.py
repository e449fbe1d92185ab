"""One short run that says what an accelerator does with this project: the planner's throughput
from B = 64 to 4096 problems, the three presets' train steps and K = 4 sweeps, a 200-step
`paper` training run on synthetic data, and each preset's step as shipped against its
convolution forms that were chosen on a CPU only, each switched: the discriminators' stride-2
convolutions folded or direct (``ModelConfig.d_conv``), the generator's stride-2 and
resize convolutions by phases or direct (``g_conv``), and the convolutions from or to one or
two channels by taps or direct (``thin_conv``). Sized for at most 8 minutes on one GPU;
each part is skipped once the time budget is spent (and says so), and the results are written
after every part, so a run cut short keeps what it measured.

    python experiments/gpu_check.py                 # -> experiments/results/gpu/<device>.{json,md}
    python experiments/gpu_check.py --reduced --out /tmp/x   # minutes on a CPU (the tests' mode)
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))  # model_bench/, a package beside this script
from model_bench import harness  # noqa: E402  (the model benchmarks' batch and timing)

FULL = dict(planner_B=(64, 256, 1024, 4096), planner_iterations=2000, presets=("tiny", "small",
            "paper"), batch=8, steps=5, sweep_k=4, train_preset="paper", train_steps=200)
# the reduced mode switches every convolution form in one program: the same code paths, one
# compile instead of one a form (what its users, the tests, wait for)
REDUCED = dict(planner_B=(4,), planner_iterations=200, presets=("tiny",), batch=4, steps=1,
               sweep_k=2, train_preset="tiny", train_steps=2, forms_together=True)


def _wall_map(B: int, n: int = 64):
    """B copies of the benchmark's wall map (a wall with a gap), start and goal either side."""
    import numpy as np

    occ = np.zeros((B, n, n), bool)
    occ[:, n // 6:n - n // 6, n // 2 - 2:n // 2 + 2] = True
    start = np.tile([n / 12 + 0.5, n / 2 + 0.5], (B, 1))
    goal = np.tile([n - n / 12 - 0.5, n / 2 + 0.5], (B, 1))
    return occ, start, goal


def planner_part(p: dict) -> dict:
    """Aggregate iterations/s of RRT* and HRRT* (a corridor heuristic) per batch size."""
    import jax
    import numpy as np

    from rgm_jax import geometry, timing
    from rgm_jax.planner import PlannerConfig, plan_batch

    out = {}
    T = p["planner_iterations"]
    for B in p["planner_B"]:
        occ, start, goal = _wall_map(B)
        h = np.repeat(geometry.corridor(occ[0], start[0], goal[0], 0.1)[None], B, 0)
        row = {}
        for alg in ("rrt_star", "hrrt_star"):
            cfg = PlannerConfig(algorithm=alg, iterations=T, max_nodes=T + 1, step=3.0)
            keys = jax.random.split(jax.random.key(B), B)
            res, run_s, comp_s = timing.timed(plan_batch, occ, start, goal,
                                              h if alg == "hrrt_star" else None, keys, cfg)
            row[alg] = dict(run_s=run_s, compile_s=comp_s, iterations_per_s=B * T / run_s,
                            solved=float(np.mean(np.asarray(res.success))))
        out[str(B)] = row
    return out


def train_part(p: dict) -> dict:
    """Per preset: one train step (compile, median step time, samples/s) and a K-member sweep
    against K sequential steps."""
    import jax
    import jax.numpy as jnp

    from rgm_jax import train

    out = {}
    for name in p["presets"]:
        cfg = train.PRESETS[name]
        batch = {k: jnp.asarray(v)
                 for k, v in harness.synthetic_batch(p["batch"], cfg.size).items()}
        one = harness.compile_and_time(train.train_step_jit,
                                       train.init_state(jax.random.key(0), cfg), batch,
                                       p["steps"])
        K = p["sweep_k"]
        _, by = harness.time_sweep_strategies(cfg, batch, K, p["steps"])
        seq_s = by.pop("sequential")["step_s"]  # K single steps, timed beside the members'
        sw = by[train.sweep_strategy()]
        out[name] = dict(batch=p["batch"], step_s=one["step_s"], compile_s=one["compile"]
                         ["total_s"], samples_per_s=p["batch"] / one["step_s"],
                         flops_per_step=one["flops_per_step"], sweep_k=K,
                         sweep_strategy=train.sweep_strategy(), sweep_step_s=sw["step_s"],
                         sequential_step_s=seq_s, sweep_over_sequential=seq_s / sw["step_s"],
                         sweep_over_sequential_by_strategy={
                             n: seq_s / v["step_s"] for n, v in by.items()})
    return out


def training_part(p: dict) -> dict:
    """``train_steps`` steps of one preset on fresh synthetic batches: wall time, the rate
    after the first (compiling) step, and whether every loss stayed finite."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from rgm_jax import train

    cfg = train.PRESETS[p["train_preset"]]
    state = train.init_state(jax.random.key(0), cfg)
    t0 = time.perf_counter()
    finite, t1 = True, None
    for i in range(p["train_steps"]):
        b = {k: jnp.asarray(v)
             for k, v in harness.synthetic_batch(p["batch"], cfg.size, seed=i).items()}
        state, m = train.train_step_jit(state, b)
        finite &= bool(np.isfinite(float(m["g_loss"])))
        if i == 0:
            jax.block_until_ready(state)
            t1 = time.perf_counter()
    jax.block_until_ready(state)
    t2 = time.perf_counter()
    n = p["train_steps"] - 1
    return dict(preset=p["train_preset"], steps=p["train_steps"], batch=p["batch"],
                wall_s=t2 - t0, first_step_s=t1 - t0,
                samples_per_s=n * p["batch"] / (t2 - t1) if n else None, finite=finite)


def conv_forms_part(p: dict) -> dict:
    """Per preset: the shipped step and, per ``ModelConfig`` field of a convolution form
    chosen on a CPU only, the step with the form the preset does not ship (the
    discriminators' stride-2 convs folded or direct; G's stride-2 and resize convs by phases
    or direct; the thin convs by taps or direct), timed alternately (each compiled first),
    and the shipped step's speed over each (above 1: the shipped form pays on this device).
    With ``forms_together`` one step with every field switched instead."""
    import dataclasses

    import jax
    import jax.numpy as jnp
    import numpy as np

    from rgm_jax import train
    from rgm_jax.train.config import D_CONVS, G_CONVS, THIN_CONVS

    out = {}
    for name in p["presets"]:
        cfg = train.PRESETS[name]
        batch = {k: jnp.asarray(v)
                 for k, v in harness.synthetic_batch(p["batch"], cfg.size).items()}
        runs = {}
        configs = {"shipped": cfg}
        others = {field: next(f for f in forms if f != getattr(cfg, field))
                  for field, forms in (("d_conv", D_CONVS), ("g_conv", G_CONVS),
                                       ("thin_conv", THIN_CONVS))}
        if p.get("forms_together"):
            configs[", ".join(f"{k}={v}" for k, v in others.items())] = dataclasses.replace(
                cfg, **others)
        else:
            for field, other in others.items():
                configs[f"{field}={other}"] = dataclasses.replace(cfg, **{field: other})
        for label, c in configs.items():
            state = train.init_state(jax.random.key(0), c)
            state, m = train.train_step_jit(state, batch)  # compiles
            jax.block_until_ready((state, m))
            runs[label] = [state, []]
        for _ in range(p["steps"]):
            for run in runs.values():
                t = time.perf_counter()
                run[0], m = train.train_step_jit(run[0], batch)
                jax.block_until_ready((run[0], m))
                run[1].append(time.perf_counter() - t)
        step_s = {k: float(np.median(v[1])) for k, v in runs.items()}
        out[name] = dict(batch=p["batch"], steps=p["steps"], step_s=step_s,
                         shipped_speedup={k: v / step_s["shipped"] for k, v in step_s.items()
                                          if k != "shipped"})
    return out


def markdown(r: dict) -> str:
    from rgm_jax import machine

    lines = [f"# Accelerator check: {r['device']}", "",
             f"{machine.one_line(r['machine'])}; {'reduced' if r['reduced'] else 'full'} mode, "
             f"{r['wall_s']:.0f} s in all. Skipped for time: {', '.join(r['skipped']) or 'none'}.",
             ""]
    if "planner" in r:
        lines += ["## Planner (wall map 64 x 64, aggregate iterations/s, compilation left out)",
                  "", "| B | RRT* it/s | HRRT* it/s | solved RRT* / HRRT* |",
                  "| --- | --- | --- | --- |"]
        for B, row in r["planner"].items():
            a, h = row["rrt_star"], row["hrrt_star"]
            lines.append(f"| {B} | {a['iterations_per_s']:,.0f} | {h['iterations_per_s']:,.0f} "
                         f"| {a['solved']:.2f} / {h['solved']:.2f} |")
        lines.append("")
    if "train" in r:
        lines += ["## Train steps and sweeps (synthetic batch)", "",
                  "| preset | batch | step (s) | samples/s | compile (s) | sweep K | "
                  "sweep / sequential |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for name, t in r["train"].items():
            lines.append(f"| {name} | {t['batch']} | {t['step_s']:.3f} | "
                         f"{t['samples_per_s']:.1f} | {t['compile_s']:.1f} | {t['sweep_k']} | "
                         f"{t['sweep_over_sequential']:.2f} |")
        lines.append("")
    if "training" in r:
        t = r["training"]
        rate = "n/a" if t["samples_per_s"] is None else f"{t['samples_per_s']:.1f}"
        lines += ["## Training run", "", f"{t['steps']} steps of `{t['preset']}` at batch "
                  f"{t['batch']}: {t['wall_s']:.1f} s ({t['first_step_s']:.1f} s the first, "
                  f"compiling), {rate} samples/s after it; losses finite: {t['finite']}.", ""]
    if "conv_forms" in r:
        lines += ["## The step's convolution forms measured on a CPU only, each switched", "",
                  "A variant is the shipped step with one `ModelConfig` field set to the form "
                  "the preset does not ship. Speed-up: the variant's step time over the shipped "
                  "step's (above 1: the shipped form pays here).", "",
                  "| preset | batch | variant | shipped step (s) | variant step (s) | "
                  "shipped's speed-up |", "| --- | --- | --- | --- | --- | --- |"]
        for name, t in r["conv_forms"].items():
            for k, v in t["shipped_speedup"].items():
                lines.append(f"| {name} | {t['batch']} | `{k}` | {t['step_s']['shipped']:.4f} "
                             f"| {t['step_s'][k]:.4f} | {v:.2f}x |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reduced", action="store_true", help="small sizes: minutes on a CPU")
    ap.add_argument("--budget-s", type=float, default=480.0, help="skip parts once spent")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "gpu")
    a = ap.parse_args(argv)

    import jax

    from rgm_jax import machine
    from rgm_jax.io_utils import write_json_atomic, write_text_atomic

    p = REDUCED if a.reduced else FULL
    dev = jax.devices()[0]
    name = f"{dev.platform}-{re.sub(r'[^A-Za-z0-9]+', '_', dev.device_kind).strip('_').lower()}"
    r = dict(device=f"{dev.platform}: {dev.device_kind}", reduced=a.reduced, params=p,
             machine=machine.describe(), skipped=[], wall_s=0.0)
    t0 = time.perf_counter()
    for part, fn in (("planner", planner_part), ("train", train_part),
                     ("training", training_part), ("conv_forms", conv_forms_part)):
        if time.perf_counter() - t0 > a.budget_s:
            r["skipped"].append(part)
            continue
        r[part] = fn(p)
        r["wall_s"] = time.perf_counter() - t0
        write_json_atomic(a.out / f"{name}.json", r)
        write_text_atomic(a.out / f"{name}.md", markdown(r))
    r["wall_s"] = time.perf_counter() - t0
    write_json_atomic(a.out / f"{name}.json", r)
    write_text_atomic(a.out / f"{name}.md", markdown(r))
    print(markdown(r))
    return r


if __name__ == "__main__":
    main()
