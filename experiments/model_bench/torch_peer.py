"""A PyTorch peer of the RGM train step, for timing ``train.train_step`` against (issue 16).

    pip install -e '.[bench-torch]'
    # or, CPU only, without the CUDA wheels:
    pip install torch --index-url https://download.pytorch.org/whl/cpu

The package never imports torch; this script imports ``rgm_jax`` for the configs only (and JAX
for ``jax_param_counts``, which traces ``train.init_state`` with ``jax.eval_shape``: shapes only).

``build(cfg)`` rebuilds a ``train.ModelConfig``'s generator and both discriminators with the
same layers and parameter counts as the Flax ones (``models/``): SAME padding as XLA pads it
(the stride-2 3x3 convs pad 0 before and 1 after), no conv bias before a BatchNorm, per-step
BatchNorm running averages (``step_stats``) and per-step GRU weights (``step_gru``), per-group
BatchNorm statistics in the discriminators (the condition's branch run once on one group and
repeated, as the Flax discriminator does), SAGAN attention with its output 1x1 conv, Flax's
initialisers. ``make_step`` is one ``train.train_step``: G's T steps in train mode, D1 then D2
on [real; h_1..h_T] detached (Adam, then weight clipping), G's loss against the updated
discriminators (their statistics left alone, their weights' gradients not computed), Adam on G.

Tensors are NCHW (PyTorch's convention; Flax's are NHWC), held in the channels_last memory
format by default (``channels_last=False``: contiguous NCHW): oneDNN's CPU convolutions prefer
channels-innermost data, and the whole step measured faster so on ``tiny`` and ``small`` alike
(interleaved runs, one thread).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from rgm_jax import train

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: model_bench, a package
from model_bench import harness  # noqa: E402  (the JAX benchmarks' batch)

CL = torch.channels_last


def _same_pad(n: int, k: int, s: int) -> tuple[int, int]:
    """XLA's SAME padding of one spatial axis of size n: (before, after)."""
    total = max((math.ceil(n / s) - 1) * s + k - n, 0)
    return total // 2, total - total // 2


@torch.no_grad()
def _lecun_normal_(w: torch.Tensor, fan_in: int) -> torch.Tensor:
    """Flax's ``lecun_normal``: a normal truncated at 2 std, rescaled to variance 1 / fan_in.
    Redraws what falls outside (``nn.init.trunc_normal_``'s inverse-CDF way is slow enough to
    dominate building the paper preset)."""
    if w.is_meta:  # shapes only (``param_counts``)
        return w
    w.normal_()
    while (out := w.abs() > 2).any():
        w[out] = torch.randn(int(out.sum()), dtype=w.dtype)
    return w.mul_(math.sqrt(1.0 / fan_in) / 0.87962566103423978)


class StepConv(nn.Module):
    """A k x k conv, SAME-padded like ``nn.Conv``, with ``steps`` kernels (0: one); step t uses
    kernel ``min(t, steps - 1)``. One ``Parameter`` a row, so a step's gradient fills its row
    only (one [steps, ...] tensor indexed by t would zero-fill the whole stack every step)."""

    def __init__(self, c_in: int, c_out: int, k: int = 3, s: int = 1, bias: bool = True,
                 steps: int = 0):
        super().__init__()
        self.k, self.s, self.steps = k, s, steps
        rows = max(steps, 1)
        self.weight = nn.ParameterList(
            _lecun_normal_(torch.empty(c_out, c_in, k, k), k * k * c_in) for _ in range(rows))
        self.bias = (nn.ParameterList(torch.zeros(c_out) for _ in range(rows)) if bias
                     else None)

    def forward(self, x_NxCxHxW, t: int = 0):
        i = min(t, self.steps - 1) if self.steps else 0
        (t0, t1), (l0, l1) = (_same_pad(n, self.k, self.s) for n in x_NxCxHxW.shape[2:])
        if (t0, l0) == (t1, l1):
            pad = (t0, l0)
        else:  # asymmetric, which conv2d's padding cannot say
            x_NxCxHxW, pad = F.pad(x_NxCxHxW, (l0, l1, t0, t1)), (0, 0)
        b = self.bias[i] if self.bias is not None else None
        return F.conv2d(x_NxCxHxW, self.weight[i], b, self.s, pad)


class StepBatchNorm(nn.Module):
    """``per_step.StepBatchNorm``: running averages of ``stat_steps`` rows, scale and bias of
    ``affine_steps`` rows (0: shared). PyTorch's native kernel, so its running variance is the
    unbiased one (Flax keeps the biased; n / (n - 1) with n = B H W, and the train step never
    reads it)."""

    def __init__(self, C: int, stat_steps: int = 0, affine_steps: int = 0,
                 momentum: float = 0.9):
        super().__init__()
        self.ns, self.na, self.momentum = stat_steps, affine_steps, 1.0 - momentum  # torch's
        self.weight = nn.ParameterList(torch.ones(C) for _ in range(max(affine_steps, 1)))
        self.bias = nn.ParameterList(torch.zeros(C) for _ in range(max(affine_steps, 1)))
        shape = (stat_steps, C) if stat_steps else (C,)
        self.register_buffer("running_mean", torch.zeros(shape))
        self.register_buffer("running_var", torch.ones(shape))

    def forward(self, x_NxCxHxW, t: int = 0):
        a = min(t, self.na - 1) if self.na else 0
        rm, rv = self.running_mean, self.running_var
        if self.ns:  # a row view: the kernel's in-place update lands in the stack
            rm, rv = rm[min(t, self.ns - 1)], rv[min(t, self.ns - 1)]
        return F.batch_norm(x_NxCxHxW, rm, rv, self.weight[a], self.bias[a], self.training,
                            self.momentum, 1e-5)


class CBR(nn.Module):
    """conv (no bias) -> BatchNorm -> ReLU, as ``generator.CBR``."""

    def __init__(self, c_in, c_out, k=3, s=1, relu=True, momentum=0.9, stat_steps=0,
                 weight_steps=0):
        super().__init__()
        self.conv = StepConv(c_in, c_out, k, s, bias=False, steps=weight_steps)
        self.bn = StepBatchNorm(c_out, stat_steps, weight_steps, momentum)
        self.relu = relu

    def forward(self, x, t=0):
        y = self.bn(self.conv(x, t), t)
        return F.relu(y) if self.relu else y


class ConvGRU(nn.Module):
    """z, r = sigmoid(conv [x, h]); h' = (1 - z) h + z CBR([x, r h]), as ``generator.ConvGRU``."""

    def __init__(self, C, momentum=0.9, stat_steps=0, weight_steps=0):
        super().__init__()
        self.gates = StepConv(2 * C, 2 * C, steps=weight_steps)
        self.candidate = CBR(2 * C, C, momentum=momentum, stat_steps=stat_steps,
                             weight_steps=weight_steps)

    def forward(self, x, h, t=0):
        z, r = torch.sigmoid(self.gates(torch.cat([x, h], 1), t)).chunk(2, 1)
        cand = self.candidate(torch.cat([x, r * h], 1), t)
        return (1.0 - z) * h + z * cand


class ResBlock(nn.Module):
    def __init__(self, C, **kw):
        super().__init__()
        self.a, self.b = CBR(C, C, **kw), CBR(C, C, relu=False, **kw)

    def forward(self, x, t=0):
        return F.relu(x + self.b(self.a(x, t), t))


class Generator(nn.Module):
    """G(z | m, q) over T steps: ``forward(q [B,2,s,s], m [B,1,s,s], z [B,1,s,s])`` -> (h,
    logits), both [T, B, 1, s, s]. Step 1 reads z, step i > 1 reads h_{i-1} (not detached)."""

    def __init__(self, cfg: train.ModelConfig):
        super().__init__()
        T, w, C = cfg.T, cfg.in_width, cfg.enc_widths[-1]
        kw = dict(momentum=cfg.bn_momentum, stat_steps=T if cfg.step_stats else 0)
        self.T = T
        self.enc_q, self.enc_m, self.enc_z = CBR(2, w, **kw), CBR(1, w, **kw), CBR(1, w, **kw)
        ins = (3 * w, *cfg.enc_widths[:-1])
        self.enc = nn.ModuleList(CBR(i, o, s=s, **kw)
                                 for i, o, s in zip(ins, cfg.enc_widths, (2, 2, 1), strict=True))
        gru = dict(kw, weight_steps=T if cfg.step_gru else 0)
        self.gru1 = ConvGRU(C, **gru)
        self.res = nn.ModuleList(ResBlock(C, **kw) for _ in range(cfg.n_res))
        self.gru2 = ConvGRU(C, **gru)
        self.dec = nn.ModuleList(CBR(i, o, **kw) for i, o in
                                 zip((C, *cfg.dec_widths[:-1]), cfg.dec_widths, strict=True))
        self.out = StepConv(cfg.dec_widths[-1], 1)

    def forward(self, q_Bx2xSxS, m_Bx1xSxS, z_Bx1xSxS):
        x, hs, logits = z_Bx1xSxS, [], []
        for t in range(self.T):
            f = torch.cat([self.enc_q(q_Bx2xSxS, t), self.enc_m(m_Bx1xSxS, t),
                           self.enc_z(x, t)], 1)
            for cbr in self.enc:
                f = cbr(f, t)
            if t == 0:  # zero hidden states, in f's shape and memory format
                g1 = g2 = torch.zeros_like(f)
            g1 = self.gru1(f, g1, t)
            y = g1
            for rb in self.res:
                y = rb(y, t)
            g2 = self.gru2(y, g2, t)
            y = g2
            for cbr in self.dec:
                y = cbr(F.interpolate(y, scale_factor=2, mode="nearest"), t)
            logit = self.out(y)
            x = torch.sigmoid(logit)
            hs.append(x)
            logits.append(logit)
        return torch.stack(hs), torch.stack(logits)


class GroupBatchNorm(nn.Module):
    """``discriminator.GroupBatchNorm``: x [G*B, C, H, W] normalised per group of B samples with
    the group's own statistics (G native batch-norm calls on contiguous batch slices); the
    running averages move towards the groups' mean statistics (biased variance, as Flax), or
    stay as they are with ``track=False`` (G's loss pass, whose updates JAX discards)."""

    def __init__(self, C: int, momentum: float = 0.9):
        super().__init__()
        self.m = momentum
        self.weight, self.bias = nn.Parameter(torch.ones(C)), nn.Parameter(torch.zeros(C))
        self.register_buffer("running_mean", torch.zeros(C))
        self.register_buffer("running_var", torch.ones(C))

    def forward(self, x_NxCxHxW, groups: int = 1, track: bool = True):
        if not self.training:
            return F.batch_norm(x_NxCxHxW, self.running_mean, self.running_var, self.weight,
                                self.bias, False, 0.0, 1e-5)
        parts = x_NxCxHxW.chunk(groups, 0)
        if track:
            with torch.no_grad():
                var_GxC, mean_GxC = zip(*(torch.var_mean(p, (0, 2, 3), correction=0)
                                          for p in parts), strict=True)
                self.running_mean.lerp_(torch.stack(mean_GxC).mean(0), 1 - self.m)
                self.running_var.lerp_(torch.stack(var_GxC).mean(0), 1 - self.m)
        return torch.cat([F.batch_norm(p, None, None, self.weight, self.bias, True, 0.0, 1e-5)
                          for p in parts], 0)


class CBLR(nn.Module):
    """conv (4x4 stride 2, no bias) -> GroupBatchNorm -> LeakyReLU(0.2)."""

    def __init__(self, c_in, c_out, momentum=0.9):
        super().__init__()
        self.conv = StepConv(c_in, c_out, 4, 2, bias=False)
        self.bn = GroupBatchNorm(c_out, momentum)

    def forward(self, x, groups=1, track=True):
        return F.leaky_relu(self.bn(self.conv(x), groups, track), 0.2)


class SelfAttention(nn.Module):
    """SAGAN: x + gamma * out(softmax(f(x)^T g(x)) v(x)), unscaled logits, gamma starts at 0."""

    def __init__(self, C: int):
        super().__init__()
        ck = max(C // 8, 1)
        self.query, self.key = StepConv(C, ck, 1), StepConv(C, ck, 1)
        self.value, self.out = StepConv(C, C, 1), StepConv(C, C, 1)
        self.gamma = nn.Parameter(torch.zeros(()))

    def forward(self, x_NxCxHxW):
        N, C, H, W = x_NxCxHxW.shape
        # [N, L, .] products: in channels_last these transposes are views, no copies
        f_NxLxK = self.query(x_NxCxHxW).flatten(2).transpose(1, 2)
        g_NxKxL = self.key(x_NxCxHxW).flatten(2)
        v_NxLxC = self.value(x_NxCxHxW).flatten(2).transpose(1, 2)
        attn_NxLxL = torch.softmax(torch.bmm(f_NxLxK, g_NxKxL), -1)  # [query, key]
        o = torch.bmm(attn_NxLxL, v_NxLxC).transpose(1, 2).reshape(N, C, H, W)
        if x_NxCxHxW.is_contiguous():  # contiguous NCHW (C > 1 tells the formats apart)
            o = o.contiguous()
        return x_NxCxHxW + self.gamma * self.out(o)


class Discriminator(nn.Module):
    """``forward(h [N,1,s,s], cond [N,c,s,s], groups, track)`` -> logits [N]; D1's cond is the
    map (c = 1), D2's the state (c = 2)."""

    def __init__(self, cfg: train.ModelConfig, c_cond: int):
        super().__init__()
        mo, bw, tw = cfg.bn_momentum, cfg.d_branch_widths, cfg.d_trunk_widths

        def branch(c_in):
            return nn.ModuleList(CBLR(i, o, mo) for i, o in zip((c_in, *bw[:-1]), bw,
                                                                strict=True))

        self.h_cblr, self.c_cblr = branch(1), branch(c_cond)
        self.h_attn, self.c_attn = SelfAttention(bw[-1]), SelfAttention(bw[-1])
        self.trunk = nn.ModuleList(CBLR(i, o, mo) for i, o in zip((2 * bw[-1], *tw[:-1]), tw,
                                                                  strict=True))
        self.trunk_attn = SelfAttention(tw[-1])
        r = cfg.size // 2 ** (len(bw) + len(tw))  # the window left: one logit conv over it
        self.logit = StepConv(tw[-1], 1, r, r)  # stride r: SAME pads nothing, i.e. VALID

    def forward(self, h, cond, groups: int = 1, track: bool = True):
        """``cond`` [N, ...] (one per sample) or [N / groups, ...] (one group's, shared by
        every group: its branch runs once and is repeated, as the Flax model does)."""
        shared = cond.shape[0] != h.shape[0]
        a, b = h, cond
        for cblr in self.h_cblr:
            a = cblr(a, groups, track)
        for cblr in self.c_cblr:
            b = cblr(b, 1 if shared else groups, track)
        b = self.c_attn(b)
        if shared:
            b = torch.cat([b] * groups, 0)
        x = torch.cat([self.h_attn(a), b], 1)
        for cblr in self.trunk:
            x = cblr(x, groups, track)
        return self.logit(self.trunk_attn(x)).reshape(h.shape[0])


def build(cfg: train.ModelConfig, channels_last: bool = True
          ) -> tuple[Generator, Discriminator, Discriminator]:
    """G, D1 (cond: the map), D2 (cond: the state) of ``cfg``, in train mode."""
    nets = Generator(cfg), Discriminator(cfg, 1), Discriminator(cfg, 2)
    if channels_last:
        for n in nets:
            n.to(memory_format=CL)
    return nets


def param_counts(cfg: train.ModelConfig) -> dict:
    """Parameters (not running statistics) of the torch peer's G, D1, D2."""
    with torch.device("meta"):  # shapes only: no memory, no initialisation
        G, D1, D2 = build(cfg, channels_last=False)
    return {k: sum(p.numel() for p in n.parameters()) for k, n in
            (("g", G), ("d1", D1), ("d2", D2))}


def jax_param_counts(cfg: train.ModelConfig) -> dict:
    """The Flax networks' parameter counts (``params``, not ``batch_stats``) of
    ``train.init_state``'s state, as bench_model counts them, from shapes: nothing runs."""
    import jax

    state = jax.eval_shape(lambda k: train.init_state(k, cfg), jax.random.key(0))
    return {k: train.param_count(getattr(state, f"{k}_params")) for k in ("g", "d1", "d2")}


def _step_weights(T: int) -> torch.Tensor:
    i = torch.arange(1, T + 1, dtype=torch.float32)
    return (i - 1.0) ** 2 / T**2


def _bce(logits, target: float):
    return F.binary_cross_entropy_with_logits(logits, torch.full_like(logits, target))


def _grad_norm(net: nn.Module) -> torch.Tensor:
    """The global gradient norm, as the JAX step's ``*_grad_norm`` metrics."""
    return torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in net.parameters()
                                                 if p.grad is not None]))


def _adam(params, lr: float, betas: tuple[float, float], eps: float) -> torch.optim.Adam:
    """optax's ``scale_by_adam`` then ``-lr`` is PyTorch's Adam (no weight decay, no amsgrad).
    Fused where this torch has it on CPU (2.4 on): one pass over each parameter, where the
    multi-tensor kernel makes several."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, betas=betas, eps=eps, fused=True)
    except RuntimeError:
        return torch.optim.Adam(params, lr=lr, betas=betas, eps=eps, foreach=True)


class TrainStep:
    """One ``train.train_step`` per call on a fixed batch; returns its losses and gradient
    norms (0-d tensors). ``nets`` = (G, D1, D2), ``opts`` their Adams."""

    def __init__(self, cfg: train.ModelConfig, hyper: train.Hyper, B: int, batch=None,
                 channels_last: bool = True, seed: int = 0):
        torch.manual_seed(seed)
        self.cfg, self.B = cfg, B
        self.hp = {f.name: float(getattr(hyper, f.name)) for f in dataclasses.fields(hyper)}
        self.nets = build(cfg, channels_last)
        fmt = CL if channels_last else torch.contiguous_format
        nb = batch if batch is not None else harness.synthetic_batch(B, cfg.size)
        self.m, self.q, self.real = (
            torch.from_numpy(np.asarray(nb[k], np.float32)).permute(0, 3, 1, 2)
            .contiguous(memory_format=fmt) for k in ("map", "state", "heuristic"))
        hp = self.hp
        self.opts = [_adam(n.parameters(), lr, (hp["b1"], hp["b2"]), hp["eps"])
                     for n, lr in zip(self.nets, (hp["lr_g"], hp["lr_d1"], hp["lr_d2"]),
                                      strict=True)]
        self.fmt, self.w_T = fmt, _step_weights(cfg.T)

    def __call__(self) -> dict:
        cfg, hp, B, T = self.cfg, self.hp, self.B, self.cfg.T
        (G, D1, D2), (og, o1, o2) = self.nets, self.opts
        m, q, real = self.m, self.q, self.real
        s = cfg.size
        z = torch.rand(B, 1, s, s) if cfg.noise == "uniform" else torch.randn(B, 1, s, s)
        z = z.contiguous(memory_format=self.fmt)

        # 1. G's T steps, train mode; its graph is kept for step 3
        h_TxBx1xSxS, logits_TxBx1xSxS = G(q, m, z)

        # 2. D1, D2 on [real; h_1..h_T], generated outputs detached
        fake = h_TxBx1xSxS.detach().flatten(0, 1)
        x_all = torch.cat([real, fake], 0)
        out = {}
        for name, D, opt, cond in (("d1", D1, o1, m), ("d2", D2, o2, q)):
            lg = D(x_all, cond, groups=T + 1)
            fake_l = lg[B:].view(T, B)
            loss = _bce(lg[:B], hp["real_target"]) + sum(_bce(fake_l[i], 0.0)
                                                         for i in range(T)) / T
            opt.zero_grad(set_to_none=True)
            loss.backward()
            out[f"{name}_grad_norm"] = _grad_norm(D)
            opt.step()
            with torch.no_grad():
                for p in D.parameters():
                    p.clamp_(-hp["clip"], hp["clip"])
            out[f"{name}_loss"] = loss.detach()

        # 3. G against the updated discriminators: gradients to h only, statistics untouched
        for D in (D1, D2):
            D.requires_grad_(False)
        hf = h_TxBx1xSxS.flatten(0, 1)
        l1 = D1(hf, m, groups=T, track=False).view(T, B)
        l2 = D2(hf, q, groups=T, track=False).view(T, B)
        for D in (D1, D2):
            D.requires_grad_(True)
        if cfg.saturating:  # log(1 - D)
            t1, t2 = F.logsigmoid(-l1), F.logsigmoid(-l2)
        else:  # -log D
            t1, t2 = -F.logsigmoid(l1), -F.logsigmoid(l2)
        adv = (self.w_T * (hp["d1_weight"] * t1 + hp["d2_weight"] * t2).mean(1)).sum()
        pix = F.binary_cross_entropy_with_logits(logits_TxBx1xSxS,
                                                 real.expand_as(logits_TxBx1xSxS))
        g_loss = hp["adv_weight"] * adv + hp["pixel_weight"] * pix
        og.zero_grad(set_to_none=True)
        g_loss.backward()
        out["g_grad_norm"] = _grad_norm(G)
        og.step()
        out.update(g_loss=g_loss.detach(), g_adv=adv.detach(), pixel=pix.detach())
        return out


def make_step(cfg: train.ModelConfig, hyper: train.Hyper, B: int, **kw) -> TrainStep:
    """A callable running one full train step on ``harness.synthetic_batch(B, cfg.size)`` (or
    ``batch=``, an NHWC dict like it); keywords go to ``TrainStep``."""
    return TrainStep(cfg, hyper, B, **kw)


class StepTimes(list):
    """Seconds per timed step; ``threads``: the intra-op thread count they ran with."""

    threads: int


def time_step(cfg: train.ModelConfig, hyper: train.Hyper, B: int, steps: int = 5,
              warmup: int = 1, threads: int | None = None, **kw) -> StepTimes:
    """``warmup`` untimed steps, then the wall time of each of ``steps`` steps. ``threads``:
    None = every CPU this process may run on, as XLA:CPU sizes its pool (torch's own default
    is the physical cores). The count stays set for the process, so ``torch.get_num_threads()``
    afterwards reads it too."""
    torch.set_num_threads(threads or len(os.sched_getaffinity(0)))
    step = make_step(cfg, hyper, B, **kw)
    for _ in range(warmup):
        step()
    ts = StepTimes()
    for _ in range(steps):
        t = time.perf_counter()
        step()
        ts.append(time.perf_counter() - t)
    ts.threads = torch.get_num_threads()
    return ts


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="time the torch peer's train step")
    ap.add_argument("--presets", default="tiny")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--contiguous", action="store_true", help="NCHW contiguous, not channels_last")
    a = ap.parse_args()
    for name in a.presets.split(","):
        cfg = train.PRESETS[name]
        ts = time_step(cfg, train.HYPER_PRESETS[name], a.batch, a.steps, a.warmup,
                       channels_last=not a.contiguous)
        print(f"{name}: params {param_counts(cfg)}, median {np.median(ts):.3g} s/step "
              f"({a.steps} steps, {ts.threads} threads)")
