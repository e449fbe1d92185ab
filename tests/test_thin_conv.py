"""Convolutions from or to one or two channels by taps (models/thin_conv.py) are XLA's."""

import dataclasses
from functools import partial

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgm_jax import train
from rgm_jax.models import CBLR, CBR
from rgm_jax.models.thin_conv import ThinConv, thin_conv


def _xla(x, k, stride):
    return jax.lax.conv_general_dilated(x, k, (stride, stride), "SAME",
                                        dimension_numbers=("NHWC", "HWIO", "NHWC"))


# (x shape, D, kernel, stride): thin inputs (the forward pass by taps) and thin outputs (the
# input gradient by taps at stride 1 with an odd kernel, XLA's otherwise); odd and non-square
# maps, the discriminators' 4 x 4 stride 2, and a map smaller than the kernel
CASES = [((3, 8, 8, 1), 5, 3, 1), ((2, 9, 7, 2), 4, 3, 1), ((2, 8, 8, 1), 3, 4, 2),
         ((2, 7, 9, 2), 3, 4, 2), ((1, 2, 3, 1), 2, 4, 2), ((2, 8, 6, 5), 1, 3, 1),
         ((2, 5, 7, 4), 2, 3, 1), ((2, 8, 8, 5), 1, 4, 2), ((2, 6, 6, 3), 1, 4, 1)]


@partial(jax.jit, static_argnums=3)  # one compile a case, not one an op
def _both(x, k, ct, stride):
    return [(y, vjp(ct)) for y, vjp in (jax.vjp(lambda x, k, f=f: f(x, k, stride), x, k)
                                       for f in (thin_conv, _xla))]


@pytest.mark.parametrize("shape,D,K,stride", CASES)
def test_thin_conv_and_its_gradients_are_xlas(shape, D, K, stride):
    """The output and the gradients to the input and the kernel, in float64, on a random
    input, kernel and cotangent."""
    rng = np.random.default_rng(sum(shape) + D + K)
    with jax.enable_x64(True):
        x = jnp.asarray(rng.normal(size=shape))
        k = jnp.asarray(rng.normal(size=(K, K, shape[-1], D)))
        out = jax.eval_shape(lambda x, k: _xla(x, k, stride), x, k).shape
        assert out == (shape[0], -(-shape[1] // stride), -(-shape[2] // stride), D)
        ct = jnp.asarray(rng.normal(size=out))
        (y, grads), (y_ref, grads_ref) = _both(x, k, ct, stride)
        np.testing.assert_allclose(y, y_ref, rtol=1e-12, atol=1e-12)
        for a, b in zip(grads, grads_ref, strict=True):
            assert float(jnp.abs(b).max()) > 0.1  # a gradient that can tell them apart
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_thin_conv_module_has_nn_convs_parameters():
    """ThinConv and nn.Conv from the same key: the same parameters (checkpoints load either
    way) and, in float32, outputs equal to rounding."""
    x = jnp.asarray(np.random.default_rng(2).random((2, 8, 8, 2)), jnp.float32)
    for kw in (dict(use_bias=True), dict(use_bias=False)):
        a, b = ThinConv(4, 3, 1, **kw), nn.Conv(4, (3, 3), padding="SAME", **kw)
        va, vb = a.init(jax.random.key(0), x), b.init(jax.random.key(0), x)
        assert jax.tree.structure(va) == jax.tree.structure(vb)
        for u, v in zip(jax.tree.leaves(va), jax.tree.leaves(vb), strict=True):
            np.testing.assert_array_equal(u, v)
        np.testing.assert_allclose(a.apply(va, x), b.apply(vb, x), rtol=1e-5, atol=1e-6)


def test_bad_shapes_and_modes_are_named():
    with pytest.raises(ValueError, match="C or D <= 2"):
        thin_conv(jnp.zeros((1, 4, 4, 3)), jnp.zeros((3, 3, 3, 3)), 1)
    with pytest.raises(ValueError, match=r"\[k, k, C, D\]"):
        thin_conv(jnp.zeros((1, 4, 4, 1)), jnp.zeros((3, 3, 2, 3)), 1)
    with pytest.raises(ValueError, match="thin='wide'"):
        CBR(4, thin="wide").init(jax.random.key(0), jnp.zeros((1, 4, 4, 2)), True)
    with pytest.raises(ValueError, match="thin='wide'"):
        CBLR(4, thin="wide").init(jax.random.key(0), jnp.zeros((1, 4, 4, 1)), True)
    with pytest.raises(ValueError, match="ModelConfig.thin_conv"):
        dataclasses.replace(train.PRESETS["tiny"], thin_conv="wide")
