"""Layers whose statistics or weights belong to one step of the generator's recurrence.

The generator runs one horizontal pass T times (a ``lax.scan``). Step 1 reads noise, later
steps read the previous heuristic, so their activations have different distributions: one
set of BatchNorm running averages for all steps is right for none of them, and eval mode
(which reads the running averages) loses to train mode (which uses the batch's own
statistics). ``StepBatchNorm`` keeps running averages ``[n, C]``, one row per step; the scan
body passes its step index ``t``. The paper's generator figure gives the GRU blocks weights
of their own at every step; ``StepConv`` holds ``[n, k, k, C_in, C_out]`` kernels for that.

Both read row ``min(t, n - 1)``: a generator run for more steps than it was trained with
(``T_infer > T``) reuses its last step's rows. ``n = 0`` means one row shared by every step,
laid out as ``nn.BatchNorm`` / ``nn.Conv`` lay it out (shape ``[C]``, ``[k, k, C_in, C_out]``).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from rgm_jax.models.batch_norm import batch_norm


def _row(v, n: int, t):
    """Row ``min(t, n - 1)`` of a per-step variable, or the variable itself when shared."""
    return v[jnp.minimum(t, n - 1)] if n else v


def _stacked(init, n: int):
    """An initializer of ``[n, *shape]`` whose rows are independent draws of ``init``."""
    if not n:
        return init

    def stacked(key, shape, dtype=jnp.float32):
        return jax.vmap(lambda k: init(k, shape[1:], dtype))(jax.random.split(key, n))

    return stacked


class StepBatchNorm(nn.Module):
    """BatchNorm over the batch and spatial axes of ``x [B, H, W, C]``.

    ``stat_steps`` rows of running mean/variance (0: shared), ``affine_steps`` rows of scale
    and bias (0: shared). Train mode normalises with the batch's statistics and moves row t
    of the running averages towards them; eval mode normalises with row t. The arithmetic is
    ``nn.BatchNorm``'s (biased variance, ``mean(x^2) - mean(x)^2``, epsilon 1e-5), so with
    both counts 0 it matches ``nn.BatchNorm`` (tested). ``grad``: how train mode is
    differentiated (``batch_norm.py``)."""

    stat_steps: int = 0
    affine_steps: int = 0
    momentum: float = 0.9
    epsilon: float = 1e-5
    grad: str = "analytic"

    @nn.compact
    def __call__(self, x, t, train: bool):
        C = x.shape[-1]
        ns, na = self.stat_steps, self.affine_steps

        def chan(v_C):  # [C] -> [1, ..., 1, C], so no rank is promoted implicitly
            return v_C.reshape((1,) * (x.ndim - 1) + (C,)).astype(x.dtype)

        stat_shape = (ns, C) if ns else (C,)
        ra_mean = self.variable("batch_stats", "mean", jnp.zeros, stat_shape, jnp.float32)
        ra_var = self.variable("batch_stats", "var", jnp.ones, stat_shape, jnp.float32)
        aff_shape = (na, C) if na else (C,)
        scale = _row(self.param("scale", nn.initializers.ones, aff_shape), na, t)
        bias = _row(self.param("bias", nn.initializers.zeros, aff_shape), na, t)
        if train:
            y, mean_1xC, var_1xC = batch_norm(x, scale, bias, eps=self.epsilon, grad=self.grad)
            if not self.is_initializing():
                m = self.momentum

                def move(ra, v):
                    if not ns:
                        return m * ra + (1 - m) * v
                    i = jnp.minimum(t, ns - 1)
                    return ra.at[i].set(m * ra[i] + (1 - m) * v)

                ra_mean.value = move(ra_mean.value, mean_1xC[0])
                ra_var.value = move(ra_var.value, var_1xC[0])
            return y
        mean, var = _row(ra_mean.value, ns, t), _row(ra_var.value, ns, t)
        y = (x - chan(mean)) * jax.lax.rsqrt(chan(var) + self.epsilon)
        return y * chan(scale) + chan(bias)


class StepConv(nn.Module):
    """A SAME-padded 2D convolution (NHWC) with ``steps`` kernels (0: one, as ``nn.Conv``);
    step t uses kernel ``min(t, steps - 1)``. Initialised like ``nn.Conv`` row by row."""

    features: int
    kernel: int = 3
    stride: int = 1
    use_bias: bool = True
    steps: int = 0

    @nn.compact
    def __call__(self, x, t):
        n = self.steps
        k_shape = (self.kernel, self.kernel, x.shape[-1], self.features)
        kernel = self.param("kernel", _stacked(nn.initializers.lecun_normal(), n),
                            (n, *k_shape) if n else k_shape)
        y = jax.lax.conv_general_dilated(
            x, _row(kernel, n, t).astype(x.dtype), (self.stride, self.stride), "SAME",
            dimension_numbers=("NHWC", "HWIO", "NHWC"))
        if self.use_bias:
            b = self.param("bias", nn.initializers.zeros, (n, self.features) if n else
                           (self.features,))
            y = y + _row(b, n, t).reshape((1, 1, 1, self.features)).astype(x.dtype)
        return y
