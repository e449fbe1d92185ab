"""The train step's parts, JAX against the PyTorch peer, timed side by side: where the gap is.

    pip install -e '.[bench-torch]'
    python experiments/model_bench/step_parts.py [--presets small,paper] [--batch 8] [--rounds 5]

XLA:CPU's thunk profile (``profile_step.py``) undercounts the convolutions, which hand their
work to a thread pool, so it cannot say which network is slow. This times whole networks
instead, in both frameworks, on the same batch: G's T steps in train mode, forward alone and
with the backward pass to its parameters (a fixed cotangent on h and the logits); D1 on
[real; h_1..h_T] (T + 1 groups), forward alone and with the backward pass to its parameters
(what D's own update differentiates); D1 scoring the T outputs with the backward pass to its
input only (what G's loss differentiates through it); and the whole step of each
(``train.train_step`` with ``train_step_jit``'s compiler options, not donating its state so
that every call starts from the same one, and ``torch_peer``'s ``TrainStep``). One process
per preset, every JAX program compiled first; then rounds of one call of every part in both
frameworks in turn, so the machine's drift hits them alike.
Writes ``step_parts.json`` and ``.md``: medians of n = rounds calls, and JAX's speed relative
to PyTorch's (torch time / JAX time: above 1, JAX is faster).
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

import numpy as np

from rgm_jax import machine

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: model_bench, a package
from model_bench import harness  # noqa: E402

PARTS = ("G forward", "G forward + backward", "D1 forward", "D1 forward + backward",
         "D1 backward to its input", "whole step")


def _jax_parts(cfg, batch, B: int) -> dict:
    """Part name -> a no-argument callable that runs that part's compiled JAX program once and
    waits for it."""
    import jax
    import jax.numpy as jnp

    from rgm_jax import train

    T, s = cfg.T, cfg.size
    st = train.init_state(jax.random.key(0), cfg)
    G, D = train.generator(cfg), train.discriminator(cfg)
    m, q, real = batch["map"], batch["state"], batch["heuristic"]
    z = jax.random.uniform(jax.random.key(1), (B, s, s, 1))
    x_all = jnp.concatenate([real, jnp.tile(0.5 * real, (T, 1, 1, 1))], 0)  # [real; T fakes]
    hf = x_all[B:]

    def g_apply(gp, stats):
        out, upd = G.apply({"params": gp, "batch_stats": stats}, q, m, z, train=True,
                           mutable=["batch_stats"])
        return out, upd["batch_stats"]

    def g_back(gp, stats):
        (h, lg), vjp, new = jax.vjp(lambda p: g_apply(p, stats), gp, has_aux=True)
        return vjp((jnp.full_like(h, 0.01), jnp.full_like(lg, 0.01)))[0], new

    def d_apply(dp, stats, x, groups):
        lg, upd = D.apply({"params": dp, "batch_stats": stats}, x, m, groups=groups,
                          train=True, mutable=["batch_stats"])
        return lg, upd

    def d_back(dp, stats):
        return jax.grad(lambda p: d_apply(p, stats, x_all, T + 1)[0].mean())(dp)

    def d_input(dp, stats, x):
        return jax.grad(lambda x: d_apply(dp, stats, x, T)[0].mean())(x)

    g_args, d_args = (st.g_params, st.g_stats), (st.d1_params, st.d1_stats)
    progs = {
        "G forward": (g_apply, g_args),
        "G forward + backward": (g_back, g_args),
        "D1 forward": (lambda dp, stats: d_apply(dp, stats, x_all, T + 1), d_args),
        "D1 forward + backward": (d_back, d_args),
        "D1 backward to its input": (d_input, (*d_args, hf)),
    }
    opts = train.step_compiler_options()
    calls = {}
    for name, (f, args) in progs.items():
        c = jax.jit(f).lower(*args).compile(compiler_options=opts)
        calls[name] = lambda c=c, args=args: jax.block_until_ready(c(*args))
    # the whole step from the same state every call: train_step_jit donates its input
    step = jax.jit(train.train_step).lower(st, batch).compile(compiler_options=opts)
    calls["whole step"] = lambda: jax.block_until_ready(step(st, batch))
    return calls


def _torch_parts(cfg, hyper, nb: dict, B: int) -> dict:
    import torch

    from model_bench import torch_peer as tp

    T, s = cfg.T, cfg.size
    step = tp.make_step(cfg, hyper, B, batch=nb)
    G, D1, _ = step.nets
    m, q, real = step.m, step.q, step.real
    z = torch.rand(B, 1, s, s).contiguous(memory_format=tp.CL)
    x_all = torch.cat([real, 0.5 * real.repeat(T, 1, 1, 1)], 0).contiguous(memory_format=tp.CL)
    hf = x_all[B:].clone().requires_grad_(True)

    def g_fwd():
        with torch.no_grad():
            G(q, m, z)

    def g_back():
        h, lg = G(q, m, z)
        torch.autograd.backward((h, lg), (torch.full_like(h, 0.01), torch.full_like(lg, 0.01)))

    def d_fwd():
        with torch.no_grad():
            D1(x_all, m, groups=T + 1)

    def d_back():
        D1(x_all, m, groups=T + 1).mean().backward()

    def d_input():
        D1.requires_grad_(False)
        torch.autograd.grad(D1(hf, m, groups=T, track=False).mean(), hf)
        D1.requires_grad_(True)

    return dict(zip(PARTS, (g_fwd, g_back, d_fwd, d_back, d_input, step), strict=True))


def compare(name: str, B: int, rounds: int) -> dict:
    import jax.numpy as jnp
    import torch

    from rgm_jax import train

    cfg = train.PRESETS[name]
    nb = harness.synthetic_batch(B, cfg.size)
    threads = len(os.sched_getaffinity(0))  # as XLA:CPU sizes its pool, as torch_peer does
    torch.set_num_threads(threads)
    jx = _jax_parts(cfg, {k: jnp.asarray(v) for k, v in nb.items()}, B)
    th = _torch_parts(cfg, train.HYPER_PRESETS[name], nb, B)
    ts = {f: {p: [] for p in PARTS} for f in ("jax", "torch")}
    for r in range(rounds + 1):  # round 0 warms every part up, untimed
        for p in PARTS:
            for f, calls in (("jax", jx), ("torch", th)):
                t = time.perf_counter()
                calls[p]()
                if r:
                    ts[f][p].append(time.perf_counter() - t)
    med = {f: {p: float(np.median(v)) for p, v in d.items()} for f, d in ts.items()}
    return dict(preset=name, batch=B, rounds=rounds, torch=torch.__version__,
                torch_threads=torch.get_num_threads(), median_s=med, times_s=ts,
                jax_speed_vs_torch={p: med["torch"][p] / med["jax"][p] for p in PARTS},
                machine=machine.describe())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="small,paper")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", type=Path, default=harness.RESULTS)
    a = ap.parse_args(argv)
    try:
        import torch  # noqa: F401
    except ImportError:
        ap.exit(2, "step_parts.py needs the PyTorch peer: pip install -e '.[bench-torch]'\n")
    from rgm_jax.io_utils import write_json_atomic, write_text_atomic

    rows = [compare(p, a.batch, a.rounds) for p in a.presets.split(",")]
    d = dict(date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), rows=rows)
    write_json_atomic(a.out / "step_parts.json", d)
    lines = ["# The train step's parts, JAX against PyTorch\n",
             f"{d['date']}, {machine.one_line(rows[0]['machine'])}, torch {rows[0]['torch']} "
             f"({rows[0]['torch_threads']} threads). `python "
             "experiments/model_bench/step_parts.py`: one process a preset; every part in both "
             "frameworks in turn, rounds times; medians of n = rounds calls. JAX's speed = "
             "torch's time / JAX's (above 1: JAX faster). D1 on [real; h_1..h_T] (T + 1 groups "
             "of the batch); its backward to the input scores the T outputs, as G's loss does.\n",
             "| preset | batch | part | n | JAX s | torch s | JAX's speed |",
             "|---|---:|---|---:|---:|---:|---:|"]
    for r in rows:
        for p in PARTS:
            lines.append(f"| {r['preset']} | {r['batch']} | {p} | {r['rounds']} "
                         f"| {r['median_s']['jax'][p]:.3g} | {r['median_s']['torch'][p]:.3g} "
                         f"| {r['jax_speed_vs_torch'][p]:.2f}x |")
    md = "\n".join(lines) + "\n"
    write_text_atomic(a.out / "step_parts.md", md)
    print(md, end="")


if __name__ == "__main__":
    main()
