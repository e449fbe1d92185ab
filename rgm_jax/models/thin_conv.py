"""Convolutions from or to one or two channels, computed tap by tap where XLA:CPU is slow.

The generator's input CBRs (the state q, 2 channels; the map m and the step input, 1 each)
and the discriminators' first convolution of the heuristic and of the condition read inputs
with one or two channels; the generator's last convolution writes one channel, so its input
gradient reads a one-channel cotangent. XLA:CPU computes such a convolution with the kernel it
uses for wide ones, which for a contraction over one or two channels runs far below the rate
of the elementwise work the same sums are (docs/model.md, "Thin convolutions"). ``thin_conv``
computes them as that elementwise work instead: for every tap (a, b) of the kernel, the
strided window of the padded input that tap reads, times the tap's [C, D] weights, summed
over the C (<= ``MAX_CHANNELS``) input channels and the taps: the same products summed in
another order. That is its forward pass when the input is thin, and its input gradient when
the output is (a stride-1 SAME conv with an odd kernel, whose input gradient is the SAME conv
of the cotangent with the kernel flipped). The rest is XLA's own gradient (``jax.vjp`` of
``lax.conv_general_dilated``; a custom VJP): differentiating the taps would give one full
reduction per kernel entry, and a contraction over the batch and the map is what XLA's weight
gradient does well.

The parameter is ``nn.Conv``'s (``kernel [k, k, C, D]``, lecun normal, an optional bias),
so checkpoints and initialisation are the same either way; ``ModelConfig.thin_conv="direct"``
keeps XLA's convolution (the reference in ``tests/test_thin_conv.py``).
"""

from __future__ import annotations

from functools import partial

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax.linen.dtypes import promote_dtype

MODES = ("taps", "direct")
MAX_CHANNELS = 2  # the widest side computed by taps: the state q's two channels

_DIMS = ("NHWC", "HWIO", "NHWC")


def _same(n: int, k: int, s: int) -> tuple[int, tuple[int, int]]:
    """Output size and (before, after) padding of a SAME convolution along one axis (XLA's)."""
    out = -(-n // s)
    pad = max((out - 1) * s + k - n, 0)
    return out, (pad // 2, pad - pad // 2)


def _direct(x, k, stride):
    return jax.lax.conv_general_dilated(x, k, (stride, stride), "SAME", dimension_numbers=_DIMS)


def _taps(x_NxHxWxC, k_KxKxCxD, stride: int):
    """The SAME convolution as a sum over taps of strided windows times [C, D] weights."""
    N, H, W, C = x_NxHxWxC.shape
    kh, kw, _, D = k_KxKxCxD.shape
    oh, ph = _same(H, kh, stride)
    ow, pw = _same(W, kw, stride)
    xp = jnp.pad(x_NxHxWxC, ((0, 0), ph, pw, (0, 0)))
    y = jnp.zeros((N, oh, ow, D), x_NxHxWxC.dtype)
    for a in range(kh):
        for b in range(kw):
            win = jax.lax.slice(xp, (0, a, b, 0),
                                (N, a + (oh - 1) * stride + 1, b + (ow - 1) * stride + 1, C),
                                (1, stride, stride, 1))  # [N, oh, ow, C]: what tap (a, b) reads
            for c in range(C):
                y = y + win[..., c:c + 1] * k_KxKxCxD[a, b, c].reshape(1, 1, 1, D)
    return y


def thin(C: int, D: int) -> bool:
    """Whether a conv from C to D channels is one ``thin_conv`` computes differently."""
    return min(C, D) <= MAX_CHANNELS


def _input_grad_by_taps(k, stride: int) -> bool:
    # the input gradient of a stride-1 SAME conv with an odd kernel is the SAME conv of the
    # cotangent with the kernel flipped and its channels swapped: by taps when D is thin
    return k.shape[-1] <= MAX_CHANNELS and stride == 1 and k.shape[0] % 2 and k.shape[1] % 2


@partial(jax.custom_vjp, nondiff_argnums=(2,))
def thin_conv(x_NxHxWxC, k_KxKxCxD, stride: int):
    """``lax.conv_general_dilated(x, k, (stride, stride), "SAME")`` (NHWC, HWIO) from C to D
    channels, at least one of them at most ``MAX_CHANNELS``: the forward pass by taps when C is,
    the input gradient by taps when D is (stride 1, odd kernels), the rest XLA's."""
    x, k = x_NxHxWxC, k_KxKxCxD
    if x.ndim != 4 or k.ndim != 4 or k.shape[2] != x.shape[-1] or not thin(*k.shape[2:]):
        raise ValueError(f"thin_conv: x {x_NxHxWxC.shape}, kernel {k_KxKxCxD.shape}; expected "
                         f"x [N, H, W, C], a [k, k, C, D] kernel and C or D <= {MAX_CHANNELS}")
    return (_taps if x.shape[-1] <= MAX_CHANNELS else _direct)(x, k, stride)


def _fwd(x, k, stride):
    return thin_conv(x, k, stride), (x, k)


def _bwd(stride, res, ct):
    x, k = res
    if not _input_grad_by_taps(k, stride):
        return jax.vjp(lambda x, k: _direct(x, k, stride), x, k)[1](ct)
    dk = jax.vjp(lambda k: _direct(x, k, stride), k)[1](ct)[0]
    return _taps(ct, jnp.flip(k, (0, 1)).transpose(0, 1, 3, 2), 1), dk


thin_conv.defvjp(_fwd, _bwd)


class ThinConv(nn.Module):
    """``nn.Conv(features, (kernel, kernel), strides=stride, padding="SAME")`` with the same
    parameters (``kernel [k, k, C, D]``, lecun normal; ``bias [D]``, zeros) for a conv from or
    to at most ``MAX_CHANNELS`` channels, computed by ``thin_conv``."""

    features: int
    kernel: int = 3
    stride: int = 1
    use_bias: bool = True

    @nn.compact
    def __call__(self, x):
        k = self.param("kernel", nn.initializers.lecun_normal(),
                       (self.kernel, self.kernel, x.shape[-1], self.features), jnp.float32)
        if self.use_bias:
            bias = self.param("bias", nn.initializers.zeros, (self.features,), jnp.float32)
            x, k, bias = promote_dtype(x, k, bias)
            return thin_conv(x, k, self.stride) + bias.reshape(1, 1, 1, self.features)
        x, k = promote_dtype(x, k)
        return thin_conv(x, k, self.stride)
