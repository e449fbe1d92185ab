"""BatchNorm's train-mode normalisation, with its gradient written out.

``batch_norm(x, scale, bias, groups=G)`` normalises ``x [N, ..., C]`` over every axis but the
last, with the statistics of each of G equal groups of the batch axis (G = 1: plain
BatchNorm), then applies the affine: ``y = (x - mean) * rsqrt(var + eps) * scale + bias``.
It also returns the groups' ``mean`` and ``var`` ``[G, C]`` for the running averages; those
carry no gradient (the losses never read them).

Why by hand: JAX differentiates the forward as written, through the mean and the variance as
separate reductions, their broadcasts and the clip, and keeps the intermediate arrays for the
backward pass. The derivative in closed form,

    dx = rstd * scale * (dy - mean(dy) - xhat * mean(dy * xhat)),   xhat = (x - mean) * rstd,

is two reductions of ``dy`` and one elementwise pass, with ``xhat`` recomputed from ``x``
(kept anyway) instead of stored. BatchNorm was the largest share of the train step's
profiled thunk time on XLA:CPU (experiments/results/profile_step.md); in the whole step the
closed form bought compile time, not step time (docs/model.md, "BatchNorm's gradient").

The variance is ``mean(x^2) - mean^2`` clipped at 0 (``nn.BatchNorm``'s) or, with
``two_pass``, ``mean((x - mean)^2)``; the derivative of either is the same expression (the
clip binds only for a channel that is constant up to rounding, where ``xhat`` and so the
expression's last term vanish, as the clipped variance's derivative does). The statistics are
taken in float32 or wider. ``grad="autodiff"`` differentiates the same forward
the way JAX would (the reference the closed form is tested against, and the benchmark's
"before").
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

GRADS = ("analytic", "autodiff")


def batch_norm(x, scale_C, bias_C, groups: int = 1, eps: float = 1e-5, two_pass: bool = False,
               grad: str = "analytic"):
    """``(y, mean_GxC, var_GxC)``: ``x`` normalised per group and scaled (module docstring)."""
    if grad not in GRADS:
        raise ValueError(f"batch_norm: grad={grad!r}; expected one of {GRADS}")
    if x.shape[0] % groups:
        raise ValueError(f"batch_norm: batch axis {x.shape[0]} is not {groups} equal groups")
    if grad == "analytic":
        y, mean, var = _normalize(x, scale_C, bias_C, groups, eps, two_pass)
    else:
        (y, mean, var), _ = _forward(x, scale_C, bias_C, groups, eps, two_pass)
    return y, jax.lax.stop_gradient(mean), jax.lax.stop_gradient(var)


def _grouped(x, groups: int):
    """``x [N, ..., C]`` as ``[G, N/G * ..., C]`` in float32 or wider."""
    wide = jnp.promote_types(jnp.float32, x.dtype)
    return x.reshape(groups, -1, x.shape[-1]).astype(wide)


def _forward(x, scale_C, bias_C, groups, eps, two_pass):
    xg = _grouped(x, groups)
    mean = xg.mean(1)
    if two_pass:
        var = jnp.square(xg - mean[:, None]).mean(1)
    else:
        var = jnp.maximum(jnp.square(xg).mean(1) - jnp.square(mean), 0.0)
    rstd = jax.lax.rsqrt(var + eps)
    scale_11C, bias_11C = (v.astype(xg.dtype).reshape(1, 1, -1) for v in (scale_C, bias_C))
    y = (xg - mean[:, None]) * rstd[:, None] * scale_11C + bias_11C
    return (y.reshape(x.shape).astype(x.dtype), mean, var), (x, mean, rstd, scale_C)


@functools.partial(jax.custom_vjp, nondiff_argnums=(3, 4, 5))
def _normalize(x, scale_C, bias_C, groups, eps, two_pass):
    return _forward(x, scale_C, bias_C, groups, eps, two_pass)[0]


def _normalize_bwd(groups, eps, two_pass, res, cts):
    dy = cts[0]  # the statistics' cotangents are zero: batch_norm stops their gradient
    x, mean, rstd, scale_C = res
    xg, dyg = _grouped(x, groups), _grouped(dy, groups)
    M = xg.shape[1]
    xhat = (xg - mean[:, None]) * rstd[:, None]
    s_dy = dyg.sum(1)  # [G, C]
    s_dyx = (dyg * xhat).sum(1)
    dx = (rstd * scale_C.astype(xg.dtype)[None])[:, None] * (
        dyg - (s_dy[:, None] + xhat * s_dyx[:, None]) / M)
    return (dx.reshape(x.shape).astype(x.dtype), s_dyx.sum(0).astype(scale_C.dtype),
            s_dy.sum(0).astype(scale_C.dtype))


_normalize.defvjp(_forward, _normalize_bwd)
