"""How far apart are the one-device and the data-parallel train step in float32, and why.

The question behind tests/test_sharded.py: when the 4-device step and the 1-device step
disagree, is it summation order or a real difference? Each is run in float32 and float64 on
the tiny preset and the test's batch, and its first-step gradients (read from Adam's first
moment, mu = (1 - b1) g after one step) and its parameters after two steps are compared with
the float64 one-device step. Then the same under XLA flags that change which reductions
XLA:CPU hands to YNNPACK (``--xla_cpu_experimental_ynn_fusion_type=``, empty: none), together
with the accuracy of one plain reduction and the number of YNNPACK fusions in the compiled
one- and four-device programs.

    python experiments/f32_equivalence.py            # writes results/f32_equivalence.{json,md}

Each configuration runs in its own interpreter (XLA reads its flags once, at start-up).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from rgm_jax import machine

HERE = Path(__file__).parent
CONFIGS = {  # name -> extra XLA flags
    "default": "",
    "no YNNPACK fusions": "--xla_cpu_experimental_ynn_fusion_type=",
}
RUNS = ("f32, 1 device", "f32, 4 devices", "f64, 4 devices")


def _worker() -> dict:
    """One XLA configuration: the comparisons, as a JSON-able dict."""
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from rgm_jax import train
    from rgm_jax.train import distributed

    cfg, B = train.PRESETS["tiny"], 8
    rng = np.random.default_rng(0)  # the batch of tests/test_sharded.py
    batch = dict(map=(rng.random((B, 32, 32, 1)) > 0.8).astype(np.float32),
                 state=(rng.random((B, 32, 32, 2)) > 0.98).astype(np.float32),
                 heuristic=(rng.random((B, 32, 32, 1)) > 0.7).astype(np.float32))
    hp = train.Hyper(pixel_weight=1.0)
    mesh = distributed.data_mesh(4)
    one_dev = jax.jit(train.guarded_train_step)
    four_dev = distributed.sharded_step(mesh)

    def run(dtype, devices):
        state = train.astype(train.init_state(jax.random.key(0), cfg, hp), dtype)
        b = train.astype(batch, dtype)
        step = one_dev if devices == 1 else four_dev
        if devices > 1:
            state, b = distributed.put(state, b, mesh)
        out = []
        for _ in range(2):
            state, _ = step(state, b)
            out.append(jax.device_get(state))
        return out, step.lower(state, b).compile().as_text().count('"__ynn_fusion"')

    def leaves(tree):
        return [np.asarray(x, np.float64) for x in jax.tree.leaves(tree)]

    def rel(want, got) -> dict:
        w, g = leaves(want), leaves(got)
        tree = float(np.sqrt(sum(np.sum((a - b) ** 2) for a, b in zip(w, g, strict=True)))
                     / np.sqrt(sum(np.sum(a ** 2) for a in w)))
        # leaves whose exact gradient is 0 (attention key biases: softmax ignores a shift
        # common to all keys) are float noise in both runs; they carry no relative error
        scale = max(float(np.linalg.norm(a)) for a in w)
        per = [float(np.linalg.norm(a - b) / np.linalg.norm(a)) for a, b in zip(w, g, strict=True)
               if np.linalg.norm(a) > 1e-6 * scale]
        return dict(tree=tree, worst_leaf=max(per))

    ref, _ = run(np.float64, 1)
    b1 = float(hp.b1)
    out = dict(runs={}, ynn_fusions={})
    for name in RUNS:
        dtype = np.float32 if name.startswith("f32") else np.float64
        devices = 1 if "1 device" in name else 4
        got, n_ynn = run(dtype, devices)
        out["ynn_fusions"][f"{dtype.__name__}, {devices} device(s)"] = n_ynn
        out["runs"][name] = {
            **{f"grad_{net}": rel(jax.tree.map(lambda m: m / (1 - b1), getattr(ref[0], opt).mu),
                                  jax.tree.map(lambda m: m / (1 - b1), getattr(got[0], opt).mu))
               for net, opt in (("G", "g_opt"), ("D1", "d1_opt"), ("D2", "d2_opt"))},
            "G_params_after_2": rel(ref[1].g_params, got[1].g_params),
        }
    x = np.random.default_rng(1).standard_normal((8, 32, 32, 8))  # a BatchNorm-sized sum
    s32 = np.asarray(jax.jit(lambda v: v.sum((0, 1, 2)))(x.astype(np.float32)), np.float64)
    out["sum_8x32x32_rel_err"] = float(np.abs(s32 - x.sum((0, 1, 2))).max()
                                       / np.abs(x.sum((0, 1, 2))).max())
    return out


def _table(res: dict) -> str:
    lines = ["# float32 against float64: the one-device and the 4-device train step", "",
             f"Machine: {machine.one_line(res['machine'])}. "
             "Tiny preset, batch 8 (the batch of tests/test_sharded.py), 4 forced host devices; "
             "n = 1 batch, 1 seed. Normwise relative error against the float64 one-device step "
             "(whole tree / worst leaf).", "",
             "| XLA flags | run | step-1 grad G | step-1 grad D1 | step-1 grad D2 | G params "
             "after 2 steps | YNNPACK fusions (1 / 4 devices, f32) | f32 sum of 8x32x32 |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for cfg, r in res["configs"].items():
        yn = r["ynn_fusions"]
        for name, v in r["runs"].items():
            cells = [f"{v[k]['tree']:.1e} / {v[k]['worst_leaf']:.1e}"
                     for k in ("grad_G", "grad_D1", "grad_D2", "G_params_after_2")]
            lines.append(f"| {cfg} (`{CONFIGS[cfg] or 'none'}`) | {name} | " + " | ".join(cells)
                         + f" | {yn['float32, 1 device(s)']} / {yn['float32, 4 device(s)']} | "
                         f"{r['sum_8x32x32_rel_err']:.1e} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(_worker()))
        return
    res = dict(configs={})
    for cfg, flags in CONFIGS.items():
        env = dict(os.environ, JAX_PLATFORMS="cpu",
                   XLA_FLAGS=f"--xla_force_host_platform_device_count=4 {flags}".strip())
        p = subprocess.run([sys.executable, __file__, "--worker"], env=env, text=True,
                           capture_output=True, check=False)
        if p.returncode:
            raise SystemExit(f"{cfg}: the worker failed:\n{p.stderr[-3000:]}")
        res["configs"][cfg] = json.loads(p.stdout.strip().splitlines()[-1])
        print(cfg, "done", flush=True)

    from rgm_jax import io_utils

    res["machine"] = machine.describe()
    a.out.mkdir(parents=True, exist_ok=True)
    io_utils.write_json_atomic(a.out / "f32_equivalence.json", res)
    io_utils.write_text_atomic(a.out / "f32_equivalence.md", _table(res))
    print(_table(res))


if __name__ == "__main__":
    main()
