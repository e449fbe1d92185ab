"""The generator's resolution-changing 3 x 3 convolutions, computed by output phases.

Two of G's convolutions change resolution, and XLA:CPU runs both far below its rate for an
ordinary convolution of the same size (docs/model.md, "The generator's resolution changes"):

- ``conv3x3_s2``, the encoder's stride-2 3 x 3 SAME convolution. Its forward pass and weight
  gradient stay XLA's; its input gradient, which XLA computes as an input-dilated
  convolution, is computed instead one output phase at a time. With SAME padding on an even
  size (nothing before, one cell after), output o reads inputs 2o, 2o + 1, 2o + 2, so the
  gradient at input 2i is ``w0 ct[i] + w2 ct[i - 1]`` and at 2i + 1 ``w1 ct[i]``: along both
  axes, four ordinary stride-1 convolutions of the cotangent (2 x 2, 2 x 1, 1 x 2 and 1 x 1
  kernels, the same products), interleaved.
- ``upsample2_conv3x3``, the decoder's nearest-neighbour x2 resize followed by a 3 x 3 SAME
  convolution. Output 2i reads resized cells 2i - 1, 2i, 2i + 1, that is, input cells i - 1,
  i, i; output 2i + 1 reads i, i, i + 1. So each output phase is a 2 x 2 convolution of the
  input itself with taps summed (``w0`` and ``w1 + w2``; ``w0 + w1`` and ``w2``): 4 of the 9
  products an output, and the resized tensor is never made.

Both are the same functions as their direct forms (sums of the same products, regrouped), with
the same parameter (``kernel [3, 3, C, D]``, as ``nn.Conv``'s), so checkpoints and
initialisation are the same either way; ``ModelConfig.g_conv="direct"`` keeps XLA's forms
(the reference in ``tests/test_phase_conv.py``).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax.linen.dtypes import promote_dtype

MODES = ("phases", "direct")

_DIMS = ("NHWC", "HWIO", "NHWC")


def _conv(x, k, stride=1, padding="VALID"):
    return jax.lax.conv_general_dilated(x, k, (stride, stride), padding, dimension_numbers=_DIMS)


def _check(name, x, k):
    N, H, W, C = x.shape
    if k.shape[:3] != (3, 3, C) or H % 2 or W % 2:
        raise ValueError(f"{name}: x {x.shape}, kernel {k.shape}; expected even H and W and a "
                         "[3, 3, C, D] kernel")


def _s2_phase_taps(k, axis):
    """Along ``axis`` of the kernel: the taps the stride-2 conv's input gradient applies at
    even inputs (to ct[i - 1], ct[i]) and at odd ones (to ct[i])."""
    k0, k1, k2 = jnp.split(k, 3, axis=axis)
    return jnp.concatenate([k2, k0], axis), k1


@jax.custom_vjp
def conv3x3_s2(x_NxHxWxC, k_3x3xCxD):
    """``lax.conv_general_dilated(x, k, (2, 2), "SAME")`` for even H and W; its input gradient
    by phases."""
    _check("conv3x3_s2", x_NxHxWxC, k_3x3xCxD)
    return _conv(x_NxHxWxC, k_3x3xCxD, 2, "SAME")


def _s2_fwd(x, k):
    return conv3x3_s2(x, k), (x, k)


def _s2_input_grad(ct_NxHoxWoxD, k_3x3xCxD):
    N, Ho, Wo, _ = ct_NxHoxWoxD.shape
    C = k_3x3xCxD.shape[2]
    ctp = jnp.pad(ct_NxHoxWoxD, ((0, 0), (1, 0), (1, 0), (0, 0)))  # ct[i - 1] at index i
    rows = []
    for p, kp in enumerate(_s2_phase_taps(k_3x3xCxD, 0)):
        cols = []
        for q, kpq in enumerate(_s2_phase_taps(kp, 1)):
            # an odd phase has one tap, at ct[i]: start one row (column) later
            src = ctp[:, p:p + Ho + 1 - p, q:q + Wo + 1 - q]
            cols.append(_conv(src, kpq.transpose(0, 1, 3, 2)))  # [N, Ho, Wo, C]
        rows.append(jnp.stack(cols, 3))  # [N, Ho, Wo, 2 (q), C]
    return jnp.stack(rows, 2).reshape(N, 2 * Ho, 2 * Wo, C)  # [N, Ho, 2 (p), Wo, 2 (q), C]


def _s2_bwd(res, ct):
    x, k = res
    dk = jax.vjp(lambda k: _conv(x, k, 2, "SAME"), k)[1](ct)[0]
    return _s2_input_grad(ct, k), dk


conv3x3_s2.defvjp(_s2_fwd, _s2_bwd)


def _up_phase_taps(k, axis):
    """Along ``axis`` of the kernel: the summed taps of the even output phase (applied to input
    cells i - 1, i) and of the odd one (to i, i + 1)."""
    k0, k1, k2 = jnp.split(k, 3, axis=axis)
    return jnp.concatenate([k0, k1 + k2], axis), jnp.concatenate([k0 + k1, k2], axis)


def upsample2_conv3x3(x_NxHxWxC, k_3x3xCxD):
    """``conv(resize(x, 2x, nearest), k, stride 1, "SAME")`` -> [N, 2H, 2W, D], by phases."""
    N, H, W, C = x_NxHxWxC.shape
    if k_3x3xCxD.shape[:3] != (3, 3, C):
        raise ValueError(f"upsample2_conv3x3: x {x_NxHxWxC.shape}, kernel {k_3x3xCxD.shape}; "
                         "expected a [3, 3, C, D] kernel")
    D = k_3x3xCxD.shape[-1]
    xp = jnp.pad(x_NxHxWxC, ((0, 0), (1, 1), (1, 1), (0, 0)))
    rows = []
    for p, kp in enumerate(_up_phase_taps(k_3x3xCxD, 0)):
        cols = [_conv(xp[:, p:p + H + 1, q:q + W + 1], kpq)  # [N, H, W, D]
                for q, kpq in enumerate(_up_phase_taps(kp, 1))]
        rows.append(jnp.stack(cols, 3))
    return jnp.stack(rows, 2).reshape(N, 2 * H, 2 * W, D)


class PhaseConv(nn.Module):
    """``nn.Conv(features, (3, 3), strides=stride, padding="SAME", use_bias=False)`` with the
    same parameter (``kernel [3, 3, C, D]``, lecun normal), computed by phases: at stride 2
    ``conv3x3_s2``, or with ``upsample`` (stride 1) ``upsample2_conv3x3`` on the input before
    its x2 nearest-neighbour resize."""

    features: int
    stride: int = 1
    upsample: bool = False

    @nn.compact
    def __call__(self, x):
        k = self.param("kernel", nn.initializers.lecun_normal(),
                       (3, 3, x.shape[-1], self.features), jnp.float32)
        x, k = promote_dtype(x, k)
        if self.upsample and self.stride == 1:
            return upsample2_conv3x3(x, k)
        if self.stride == 2 and not self.upsample:
            return conv3x3_s2(x, k)
        raise ValueError(f"PhaseConv: stride={self.stride}, upsample={self.upsample}; "
                         "expected stride 2, or stride 1 with upsample")
