"""The RGM discriminators: D1(h | m) (safety) and D2(h | q) (connectivity). Flax linen, like
the generator (explicit param / batch_stats pytrees, see ``generator.py``).

Both share one architecture, ``Discriminator``: the heuristic h and the condition c (the map m
for D1, the state q for D2) each pass their own branch of conv-BatchNorm-LeakyReLU (CBLR)
modules (``branch_widths``, each stride 2) and a SAGAN self-attention module; the two are
concatenated and pass more stride-2 CBLR modules (``trunk_widths``), a second self-attention,
and a final conv over the whole remaining window (4 x 4 x 512 at the paper's size) to one
logit per sample. ``sigmoid(logit)`` is the score D in (0, 1); the losses work on logits.

Where the attention sits: the paper puts one attention right after the first CBLR of each
branch, at 32 x 32 (1024 positions), where it dominated a PyTorch implementation's time. Here
each branch downsamples ``len(branch_widths)`` times first (2 by default: attention at 16 x 16,
256 positions, 16x fewer pairs).

One call for the real batch and all T generated outputs: ``__call__(h, c, groups=G)`` takes
inputs stacked along the batch axis as G equal groups ([real; h_1; ...; h_T], so G = T + 1)
and ``GroupBatchNorm`` normalises every group with its own batch statistics. The forward
pass therefore equals G separate calls (what a PyTorch loop of D(real), D(h_i) does), while
XLA sees one batch of (T + 1) B samples. Running statistics are updated with the mean of the
group statistics.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax.numpy as jnp

from rgm_jax.models.batch_norm import batch_norm
from rgm_jax.models.space_to_depth import MODES as S2D_MODES
from rgm_jax.models.space_to_depth import Conv4x4S2
from rgm_jax.models.thin_conv import MODES as THIN_MODES
from rgm_jax.models.thin_conv import ThinConv, thin


class GroupBatchNorm(nn.Module):
    """BatchNorm over x [G*B, ..., C] whose batch statistics are taken per group of B samples.

    Train mode: normalise each group with its own mean/variance (over B and the spatial axes)
    and update ``batch_stats`` (mean, var of shape [C]) with the groups' average. Eval mode:
    use the running averages. The variance is ``mean((x - mean)^2)``; ``grad``: how train mode
    is differentiated (``batch_norm.py``)."""

    groups: int = 1
    momentum: float = 0.9
    epsilon: float = 1e-5
    grad: str = "analytic"

    @nn.compact
    def __call__(self, x, train: bool):
        C = x.shape[-1]

        def chan(v_C):  # [C] -> [1, ..., 1, C]: broadcast over channels, ranks equal
            return v_C.reshape((1,) * (x.ndim - 1) + (C,))

        ra_mean = self.variable("batch_stats", "mean", lambda: jnp.zeros((C,), jnp.float32))
        ra_var = self.variable("batch_stats", "var", lambda: jnp.ones((C,), jnp.float32))
        scale = self.param("scale", nn.initializers.ones, (C,))
        bias = self.param("bias", nn.initializers.zeros, (C,))
        if train:
            y, mean_GxC, var_GxC = batch_norm(x, scale, bias, self.groups, self.epsilon,
                                              two_pass=True, grad=self.grad)
            if not self.is_initializing():
                m = self.momentum
                ra_mean.value = m * ra_mean.value + (1 - m) * mean_GxC.mean(0)
                ra_var.value = m * ra_var.value + (1 - m) * var_GxC.mean(0)
            return y
        y = (x - chan(ra_mean.value)) * (1.0 / jnp.sqrt(chan(ra_var.value) + self.epsilon))
        return y * chan(scale) + chan(bias)


class CBLR(nn.Module):
    """conv (4x4, stride 2 by default) -> GroupBatchNorm -> LeakyReLU(0.2).

    ``thin``: how a conv of an input with at most two channels (the heuristic, the map, the
    state) is computed (``thin_conv.py``: ``"taps"``, or ``"direct"``). ``conv``: how a 4x4
    stride-2 conv of a wider input is computed (``space_to_depth.py``: folded into a stride-1
    conv, or ``"direct"``); a one-channel input is never folded (that measured slower), nor an
    odd-sized one (the fold needs even sizes). The same parameter and function either way."""

    features: int
    stride: int = 2
    groups: int = 1
    bn_momentum: float = 0.9
    bn_grad: str = "analytic"
    conv: str = "space_to_depth"
    thin: str = "taps"

    @nn.compact
    def __call__(self, x, train: bool):
        if self.conv not in S2D_MODES:
            raise ValueError(f"CBLR: conv={self.conv!r}; expected one of {S2D_MODES}")
        if self.thin not in THIN_MODES:
            raise ValueError(f"CBLR: thin={self.thin!r}; expected one of {THIN_MODES}")
        even = x.shape[1] % 2 == 0 and x.shape[2] % 2 == 0
        k = 4 if self.stride == 2 else 3
        if self.thin == "taps" and thin(x.shape[-1], self.features):
            x = ThinConv(self.features, k, self.stride, use_bias=False, name="Conv_0")(x)
        elif self.stride == 2 and self.conv == "space_to_depth" and x.shape[-1] > 1 and even:
            x = Conv4x4S2(self.features, name="Conv_0")(x)
        else:
            x = nn.Conv(self.features, (k, k), strides=(self.stride,) * 2, padding="SAME",
                        use_bias=False, name="Conv_0")(x)
        x = GroupBatchNorm(self.groups, self.bn_momentum, grad=self.bn_grad)(x, train)
        return nn.leaky_relu(x, 0.2)


class SelfAttention(nn.Module):
    """SAGAN self-attention: x + gamma * o(softmax(f(x)^T g(x)) v(x)), gamma initialised 0."""

    @nn.compact
    def __call__(self, x):
        N, H, W, C = x.shape
        ck = max(C // 8, 1)
        f = nn.Conv(ck, (1, 1), name="query")(x).reshape(N, H * W, ck)
        g = nn.Conv(ck, (1, 1), name="key")(x).reshape(N, H * W, ck)
        v = nn.Conv(C, (1, 1), name="value")(x).reshape(N, H * W, C)
        attn = nn.softmax(jnp.einsum("nqc,nkc->nqk", f, g), axis=-1)
        o = jnp.einsum("nqk,nkc->nqc", attn, v).reshape(N, H, W, C)
        o = nn.Conv(C, (1, 1), name="out")(o)
        gamma = self.param("gamma", nn.initializers.zeros, ())
        return x + gamma * o


class Discriminator(nn.Module):
    """``__call__(h [N,s,s,1], cond, groups=1, train=True)`` -> logits [N]. ``cond`` is
    [N,s,s,c], one condition per sample, or [N/groups,s,s,c], one group's conditions that every
    group shares (the training step's case: the real batch and each of the T outputs are judged
    against the same maps or states). A shared condition's branch runs once, on one group, and
    its output is repeated for every group: the same function (its batch statistics per group
    are that one group's), without computing the same branch groups times."""

    branch_widths: Sequence[int] = (8, 16)
    trunk_widths: Sequence[int] = (16, 32)
    bn_momentum: float = 0.9
    bn_grad: str = "analytic"
    conv: str = "space_to_depth"  # CBLR's
    thin: str = "taps"  # CBLR's

    @nn.compact
    def __call__(self, h, cond, groups: int = 1, train: bool = True):
        N = h.shape[0]
        assert N % groups == 0, (h.shape, groups)
        assert cond.shape[0] in (N, N // groups), (h.shape, cond.shape, groups)
        shared = cond.shape[0] != N
        kw = dict(bn_momentum=self.bn_momentum, bn_grad=self.bn_grad, conv=self.conv,
                  thin=self.thin)

        def branch(x, name, groups):
            for j, w in enumerate(self.branch_widths):
                x = CBLR(w, groups=groups, name=f"{name}_cblr{j}", **kw)(x, train)
            return SelfAttention(name=f"{name}_attn")(x)

        c = branch(cond.astype(h.dtype), "c", 1 if shared else groups)
        if shared:
            c = jnp.tile(c, (groups,) + (1,) * (c.ndim - 1))
        x = jnp.concatenate([branch(h, "h", groups), c], axis=-1)
        for j, w in enumerate(self.trunk_widths):
            x = CBLR(w, groups=groups, name=f"trunk_cblr{j}", **kw)(x, train)
        x = SelfAttention(name="trunk_attn")(x)
        H, W = x.shape[1:3]
        logit = nn.Conv(1, (H, W), padding="VALID", name="logit")(x)
        return logit.reshape(h.shape[0])
