"""BatchNorm's closed-form gradient (rgm_jax/models/batch_norm.py) against JAX's derivative of
the same forward, in float64 (where the two can only differ by rounding), and the forward
against NumPy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgm_jax.models.batch_norm import batch_norm


def _inputs(seed, shape, C):
    rng = np.random.default_rng(seed)
    # an offset and a spread per channel, as convolution outputs have
    x = rng.normal(size=shape + (C,)) * rng.uniform(0.1, 5, C) + rng.normal(size=C) * 3
    scale, bias = rng.normal(size=C), rng.normal(size=C)
    w = rng.normal(size=shape + (C,))  # the loss's weights: any cotangent
    return x, scale, bias, w


CASES = [((6, 5, 5), 4, 1, False), ((6, 5, 5), 4, 3, True), ((12, 3), 7, 4, False),
         ((8, 4, 4), 3, 8, True), ((2, 9, 9), 16, 2, False)]


@pytest.mark.parametrize("shape,C,groups,two_pass", CASES)
def test_closed_form_gradient_is_autodiffs(shape, C, groups, two_pass):
    with jax.enable_x64(True):
        x, scale, bias, w = (jnp.asarray(a) for a in _inputs(len(shape) + C, shape, C))

        def loss(grad):
            def f(x, scale, bias):
                y, mean, var = batch_norm(x, scale, bias, groups, two_pass=two_pass, grad=grad)
                # the statistics feed the loss too: they must carry no gradient either way
                return jnp.sum(jnp.tanh(y) * w) + jnp.sum(mean) + jnp.sum(var)
            return jax.jit(jax.value_and_grad(f, argnums=(0, 1, 2)))

        (l_a, g_a), (l_r, g_r) = loss("analytic")(x, scale, bias), loss("autodiff")(x, scale, bias)
        np.testing.assert_allclose(l_a, l_r, rtol=1e-13)
        for a, r, name in zip(g_a, g_r, ("x", "scale", "bias"), strict=True):
            np.testing.assert_allclose(a, r, rtol=1e-10, atol=1e-12, err_msg=name)
            assert np.abs(r).max() > 1e-3, name  # a gradient that is there to compare


def test_forward_is_the_textbook_formula():
    x, scale, bias, _ = _inputs(0, (6, 3, 3), 5)
    G = 3
    with jax.enable_x64(True):
        y, mean, var = batch_norm(jnp.asarray(x), jnp.asarray(scale), jnp.asarray(bias), G)
        y2, _, var2 = batch_norm(jnp.asarray(x), jnp.asarray(scale), jnp.asarray(bias), G,
                                 two_pass=True)
    xg = x.reshape(G, -1, 5)
    m, v = xg.mean(1), xg.var(1)
    want = ((xg - m[:, None]) / np.sqrt(v[:, None] + 1e-5) * scale + bias).reshape(x.shape)
    np.testing.assert_allclose(mean, m, rtol=1e-12)
    for got_v, got_y in ((var, y), (var2, y2)):
        np.testing.assert_allclose(got_v, v, rtol=1e-9)
        np.testing.assert_allclose(got_y, want, rtol=1e-9, atol=1e-12)


def test_bad_groups_and_grad_are_named():
    x = jnp.zeros((6, 2))
    with pytest.raises(ValueError, match="6 is not 4 equal groups"):
        batch_norm(x, jnp.ones(2), jnp.zeros(2), 4)
    with pytest.raises(ValueError, match="grad='exact'"):
        batch_norm(x, jnp.ones(2), jnp.zeros(2), grad="exact")
