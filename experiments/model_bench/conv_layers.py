"""Every convolution of a preset, one at a time, XLA:CPU against PyTorch's oneDNN: the kernels.

    pip install -e '.[bench-torch]'
    python experiments/model_bench/conv_layers.py [--presets small] [--batch 8] [--rounds 11]

The train step is bound by its convolutions (``profile_step.py``, ``step_parts.py``), so this
times each kind of convolution the preset's networks run, alone, at its shape in the step, in
both frameworks: the forward pass, the input gradient and the weight gradient, separately.
Shapes: G's at ``batch x T`` samples (its T steps' worth as one batch), the discriminators' at
``batch x (T + 1)`` (the real batch and the T outputs) for the heuristic's branch and the
trunk and ``batch`` for the condition's branch; every convolution in its direct form (XLA's
``conv_general_dilated`` with the train step's compiler options; ``torch.nn.functional.
conv2d`` and ``aten.convolution_backward`` on channels_last tensors, as many threads as
cores), and for the ones ``ModelConfig.thin_conv`` computes by taps, that form too (what the
step runs; ``models/thin_conv.py``). The generator's resolution changes and the folded
discriminator convs are timed in their direct form only (their reformulations are timed in
the step by ``step_variants.py``). One process; every program compiled first, then rounds of
one call of every entry in both frameworks in turn; medians of n = rounds calls. Writes
``conv_layers.json`` and ``.md``.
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

PASSES = ("forward", "input gradient", "weight gradient")


def layers(cfg, B: int) -> list[dict]:
    """The preset's convolution kinds: name, batch N, map H, C -> D, kernel k, stride s, and
    whether its input gradient is ever needed (not for a data input)."""
    s, T, C = cfg.size, cfg.T, cfg.enc_widths[-1]
    e0, e1 = cfg.enc_widths[:2]
    d0, d1 = cfg.dec_widths
    b0, b1 = cfg.d_branch_widths
    t0, t1 = cfg.d_trunk_widths
    G, Dh = B * T, B * (T + 1)
    rows = [("G enc_q (state)", G, s, 2, cfg.in_width, 3, 1, False),
            ("G enc_m (map)", G, s, 1, cfg.in_width, 3, 1, False),
            ("G enc_z (step input)", G, s, 1, cfg.in_width, 3, 1, True),
            ("G enc_0", G, s, 3 * cfg.in_width, e0, 3, 2, True),
            ("G enc_1", G, s // 2, e0, e1, 3, 2, True),
            ("G enc_2", G, s // 4, e1, C, 3, 1, True),
            ("G GRU gates", G, s // 4, 2 * C, 2 * C, 3, 1, True),
            ("G GRU candidate", G, s // 4, 2 * C, C, 3, 1, True),
            ("G residual", G, s // 4, C, C, 3, 1, True),
            ("G dec_0 (after the resize)", G, s // 2, C, d0, 3, 1, True),
            ("G dec_1 (after the resize)", G, s, d0, d1, 3, 1, True),
            ("G out", G, s, d1, 1, 3, 1, True),
            ("D h_cblr0 (heuristic)", Dh, s, 1, b0, 4, 2, True),
            ("D c_cblr0 (map)", B, s, 1, b0, 4, 2, False),
            ("D h_cblr1", Dh, s // 2, b0, b1, 4, 2, True),
            ("D trunk_cblr0", Dh, s // 4, 2 * b1, t0, 4, 2, True),
            ("D trunk_cblr1", Dh, s // 8, t0, t1, 4, 2, True)]
    keys = ("name", "N", "H", "C", "D", "k", "stride", "input_grad")
    return [dict(zip(keys, r, strict=True)) for r in rows]


def _jax_calls(L: dict, rng) -> dict:
    """(form, pass) -> a no-argument callable running that compiled program once, waited for."""
    import jax
    import jax.numpy as jnp

    from rgm_jax import train
    from rgm_jax.models.thin_conv import thin, thin_conv

    N, H, C, D, k, s = (L[f] for f in ("N", "H", "C", "D", "k", "stride"))
    Ho = -(-H // s)
    x = jnp.asarray(rng.random((N, H, H, C)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(k, k, C, D)) * 0.1, jnp.float32)
    ct = jnp.asarray(rng.random((N, Ho, Ho, D)), jnp.float32)
    forms = {"XLA": lambda x, w: jax.lax.conv_general_dilated(
        x, w, (s, s), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))}
    if thin(C, D):
        forms["taps"] = lambda x, w: thin_conv(x, w, s)
    progs = {"forward": lambda f: lambda x, w, ct: f(x, w),
             "input gradient": lambda f: lambda x, w, ct: jax.vjp(lambda x: f(x, w), x)[1](ct),
             "weight gradient": lambda f: lambda x, w, ct: jax.vjp(lambda w: f(x, w), w)[1](ct)}
    opts = train.step_compiler_options()
    calls = {}
    for form, f in forms.items():
        for p, make in progs.items():
            if p == "input gradient" and not L["input_grad"]:
                continue
            c = jax.jit(make(f)).lower(x, w, ct).compile(compiler_options=opts)
            calls[(form, p)] = lambda c=c: jax.block_until_ready(c(x, w, ct))
    return calls


def _torch_calls(L: dict, rng) -> dict:
    import torch

    N, H, C, D, k, s = (L[f] for f in ("N", "H", "C", "D", "k", "stride"))
    Ho = -(-H // s)
    cl = torch.channels_last
    x = torch.tensor(rng.random((N, C, H, H)), dtype=torch.float32).contiguous(memory_format=cl)
    w = torch.tensor(rng.normal(size=(D, C, k, k)) * 0.1,
                     dtype=torch.float32).contiguous(memory_format=cl)
    ct = torch.tensor(rng.random((N, D, Ho, Ho)), dtype=torch.float32).contiguous(memory_format=cl)
    # XLA's SAME output size with a symmetric padding: the same cost (XLA pads a 3 x 3 stride-2
    # conv of an even map (0, 1), which torch's padding argument cannot say)
    pad = (k - 1) // 2 if k % 2 else 1

    def fwd():
        with torch.no_grad():
            torch.nn.functional.conv2d(x, w, stride=s, padding=pad)

    def grad(mask):
        return lambda: torch.ops.aten.convolution_backward(
            ct, x, w, None, (s, s), (pad, pad), (1, 1), False, (0, 0), 1, mask)

    calls = {("oneDNN", "forward"): fwd, ("oneDNN", "weight gradient"): grad((False, True, False))}
    if L["input_grad"]:
        calls[("oneDNN", "input gradient")] = grad((True, False, False))
    return calls


def compare(name: str, B: int, rounds: int) -> dict:
    import torch

    from rgm_jax import train

    cfg = train.PRESETS[name]
    torch.set_num_threads(len(os.sched_getaffinity(0)))  # as XLA:CPU sizes its pool
    rng = np.random.default_rng(0)
    Ls = layers(cfg, B)
    calls = [{**_jax_calls(L, rng), **_torch_calls(L, rng)} for L in Ls]
    for cs in calls:  # warm-up: the first call of a program pays for more than its work
        for f in cs.values():
            f()
    ts = [{key: [] for key in cs} for cs in calls]
    for _ in range(rounds):
        for cs, t in zip(calls, ts, strict=True):
            for key, f in cs.items():
                t0 = time.perf_counter()
                f()
                t[key].append(time.perf_counter() - t0)
    out = []
    for L, t in zip(Ls, ts, strict=True):
        med = {f"{form} {p}": float(np.median(v)) for (form, p), v in t.items()}
        out.append({**L, "median_s": med, "times_s": {f"{a} {b}": v for (a, b), v in t.items()}})
    return dict(preset=name, batch=B, rounds=rounds, torch=torch.__version__,
                torch_threads=torch.get_num_threads(), layers=out, machine=machine.describe())


def markdown(d: dict) -> str:
    r0 = d["rows"][0]
    lines = ["# Each convolution alone, XLA:CPU against PyTorch (oneDNN)\n",
             f"{d['date']}, {machine.one_line(r0['machine'])}, torch {r0['torch']} "
             f"({r0['torch_threads']} threads). `python experiments/model_bench/conv_layers.py`: "
             "every convolution kind of the preset at its shape in the step (G at batch x T "
             "samples, D's heuristic branch and trunk at batch x (T + 1), its condition branch at "
             "batch), one at a time; XLA: `conv_general_dilated` with the train step's "
             "compiler options; taps: `models/thin_conv.py`, what the step runs for those "
             "rows; oneDNN: PyTorch's. Medians of n = rounds calls, in ms; speed = oneDNN's "
             "time / the form's (above 1: faster than PyTorch). -: a pass the step never "
             "runs (the gradient to a data input).\n",
             "| preset | conv | N | H | C -> D | k / stride | pass | XLA ms | taps ms "
             "| oneDNN ms | XLA's speed | taps' speed |",
             "|---|---|---:|---:|---|---|---|---:|---:|---:|---:|---:|"]
    for r in d["rows"]:
        for L in r["layers"]:
            for p in PASSES:
                m = L["median_s"]
                if f"oneDNN {p}" not in m:
                    continue
                o = m[f"oneDNN {p}"]
                cells = []
                for form in ("XLA", "taps"):
                    v = m.get(f"{form} {p}")
                    cells.append(("-", "-") if v is None else (f"{1e3 * v:.2f}", f"{o / v:.2f}x"))
                lines.append(
                    f"| {r['preset']} | {L['name']} | {L['N']} | {L['H']} | {L['C']} -> "
                    f"{L['D']} | {L['k']} / {L['stride']} | {p} | {cells[0][0]} | "
                    f"{cells[1][0]} | {1e3 * o:.2f} | {cells[0][1]} | {cells[1][1]} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="small")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=11)
    ap.add_argument("--out", type=Path, default=harness.RESULTS)
    a = ap.parse_args(argv)
    try:
        import torch  # noqa: F401
    except ImportError:
        sys.exit("conv_layers.py needs PyTorch: pip install -e '.[bench-torch]'")
    from rgm_jax.io_utils import write_json_atomic, write_text_atomic

    rows = [compare(p, a.batch, a.rounds) for p in a.presets.split(",")]
    d = dict(date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), rows=rows)
    write_json_atomic(a.out / "conv_layers.json", d)
    md = markdown(d)
    write_text_atomic(a.out / "conv_layers.md", md)
    print(md)


if __name__ == "__main__":
    main()
