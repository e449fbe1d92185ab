"""The folded 4x4 stride-2 convolution (models/space_to_depth.py) is XLA's strided one."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgm_jax import train
from rgm_jax.models import CBLR
from rgm_jax.models.space_to_depth import conv4x4_s2


def _strided(x, k):
    return jax.lax.conv_general_dilated(x, k, (2, 2), "SAME",
                                        dimension_numbers=("NHWC", "HWIO", "NHWC"))


@pytest.mark.parametrize("shape,D", [((2, 8, 8, 3), 5), ((1, 4, 6, 2), 1), ((3, 2, 2, 7), 4)])
def test_folded_conv_and_its_gradients_are_the_strided_conv(shape, D):
    """Forward and both gradients equal XLA's stride-2 SAME convolution in float64, on
    random inputs, kernels and cotangents (non-square maps and the smallest map included)."""
    rng = np.random.default_rng(sum(shape) + D)
    with jax.enable_x64(True):
        x = jnp.asarray(rng.normal(size=shape))
        k = jnp.asarray(rng.normal(size=(4, 4, shape[-1], D)))
        y, vjp = jax.vjp(conv4x4_s2, x, k)
        y_ref, vjp_ref = jax.vjp(_strided, x, k)
        assert y.shape == y_ref.shape == (shape[0], shape[1] // 2, shape[2] // 2, D)
        np.testing.assert_allclose(y, y_ref, rtol=1e-12, atol=1e-12)
        ct = jnp.asarray(rng.normal(size=y.shape))
        for a, b in zip(vjp(ct), vjp_ref(ct), strict=True):
            assert float(jnp.abs(b).max()) > 0.1  # a gradient that can tell them apart
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="even H and W"):
        conv4x4_s2(jnp.zeros((1, 5, 4, 2)), jnp.zeros((4, 4, 2, 3)))
    with pytest.raises(ValueError, match=r"\[4, 4, C, D\]"):
        conv4x4_s2(jnp.zeros((1, 4, 4, 2)), jnp.zeros((3, 3, 2, 3)))
    with pytest.raises(ValueError, match="conv='folded'"):
        CBLR(4, conv="folded").init(jax.random.key(0), jnp.zeros((1, 4, 4, 2)), True)
    with pytest.raises(ValueError, match="ModelConfig.d_conv"):
        dataclasses.replace(train.PRESETS["tiny"], d_conv="folded")


def test_an_odd_sized_input_stays_direct():
    """The fold covers even sizes; a CBLR given an odd-sized map convolves it directly, with
    the same parameter, rather than failing."""
    x = jnp.asarray(np.random.default_rng(1).normal(size=(2, 5, 6, 3)), jnp.float32)
    blocks = [CBLR(4, conv=c) for c in ("space_to_depth", "direct")]
    v = blocks[1].init(jax.random.key(0), x, True)
    (a, _), (b, _) = (m.apply(v, x, True, mutable=["batch_stats"]) for m in blocks)
    assert a.shape == (2, 3, 3, 4)
    np.testing.assert_array_equal(a, b)


O0 = {"xla_backend_optimization_level": 0}  # as train.init_state: the draws compile slowly


@functools.cache
def _d_programs(cfg):
    """The tiny discriminator's init and its logits with their gradients to the parameters and
    the input, compiled once a config: the configs two parametrisations share compile once."""
    D = train.discriminator(cfg)

    def logits_and_grads(v, h, q):
        def f(p, h):
            lg, _ = D.apply({**v, "params": p}, h, q, groups=2, train=True,
                            mutable=["batch_stats"])
            return jnp.sum(lg * jnp.arange(1.0, 7.0)), lg
        (_, lg), g = jax.value_and_grad(f, argnums=(0, 1), has_aux=True)(v["params"], h)
        return lg, g

    init = jax.jit(lambda k, h, q: D.init(k, h, q, groups=2), compiler_options=O0)
    return init, jax.jit(logits_and_grads, compiler_options=O0)


@pytest.mark.slow
@pytest.mark.parametrize("field,forms", [("d_conv", ("space_to_depth", "direct")),
                                         ("thin_conv", ("taps", "direct"))])
def test_discriminator_is_the_same_function_either_way(field, forms):
    """The tiny discriminator with folded and with direct stride-2 convs, and with its
    convs of one- and two-channel inputs by taps (models/thin_conv.py) and direct: the same
    parameters from the same key (so checkpoints load either way), the same logits, and the
    same gradients to its parameters and to its input (what D's update and G's loss use), in
    float64."""
    cfg = train.PRESETS["tiny"]
    progs = [_d_programs(dataclasses.replace(cfg, **{field: c})) for c in forms]
    rng = np.random.default_rng(0)
    s = cfg.size
    h = jnp.asarray(rng.random((6, s, s, 1)), jnp.float32)
    q = jnp.asarray(rng.random((3, s, s, 2)), jnp.float32)  # D2's condition: two channels
    vs = [init(jax.random.key(1), h, q) for init, _ in progs]
    for a, b in zip(jax.tree.leaves(vs[0]), jax.tree.leaves(vs[1]), strict=True):
        np.testing.assert_array_equal(a, b)
    assert jax.tree.structure(vs[0]) == jax.tree.structure(vs[1])
    with jax.enable_x64(True):
        v = train.astype(vs[0], np.float64)
        h64, q64 = h.astype(jnp.float64), q.astype(jnp.float64)
        (lg_a, g_a), (lg_b, g_b) = (f(v, h64, q64) for _, f in progs)
        np.testing.assert_allclose(lg_a, lg_b, rtol=1e-12, atol=1e-12)
        for a, b in zip(jax.tree.leaves(g_a), jax.tree.leaves(g_b), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
        assert float(jnp.abs(g_a[1]).max()) > 0  # the input gradient is not trivially zero
