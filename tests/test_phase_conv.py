"""G's resolution-changing convolutions by phases (models/phase_conv.py) are XLA's direct ones."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgm_jax import train
from rgm_jax.models.generator import CBR, _upsample2
from rgm_jax.models.phase_conv import PhaseConv, conv3x3_s2, upsample2_conv3x3

_DIMS = ("NHWC", "HWIO", "NHWC")


def _strided(x, k):
    return jax.lax.conv_general_dilated(x, k, (2, 2), "SAME", dimension_numbers=_DIMS)


def _resize_conv(x, k):
    return jax.lax.conv_general_dilated(_upsample2(x), k, (1, 1), "SAME", dimension_numbers=_DIMS)


def _same_with_gradients(f, f_ref, shape, D, seed):
    """f and f_ref give the same output and the same gradients to both arguments, in float64,
    on a random input, kernel and cotangent."""
    rng = np.random.default_rng(seed)
    with jax.enable_x64(True):
        x = jnp.asarray(rng.normal(size=shape))
        k = jnp.asarray(rng.normal(size=(3, 3, shape[-1], D)))
        ct = jnp.asarray(rng.normal(size=jax.eval_shape(f_ref, x, k).shape))

        @jax.jit  # one compile a function, not one an op
        def both(x, k, ct):
            return [(y, vjp(ct)) for y, vjp in (jax.vjp(g, x, k) for g in (f, f_ref))]

        (y, grads), (y_ref, grads_ref) = both(x, k, ct)
        np.testing.assert_allclose(y, y_ref, rtol=1e-12, atol=1e-12)
        for a, b in zip(grads, grads_ref, strict=True):
            assert float(jnp.abs(b).max()) > 0.1  # a gradient that can tell them apart
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    return y.shape


@pytest.mark.parametrize("shape,D", [((2, 8, 8, 3), 5), ((1, 4, 6, 2), 1), ((3, 2, 2, 7), 4)])
def test_stride2_conv_and_its_gradients_are_xlas(shape, D):
    """Non-square maps, one output channel and the smallest even map included."""
    out = _same_with_gradients(conv3x3_s2, _strided, shape, D, sum(shape) + D)
    assert out == (shape[0], shape[1] // 2, shape[2] // 2, D)


@pytest.mark.parametrize("shape,D", [((2, 4, 4, 3), 5), ((1, 3, 5, 2), 1), ((2, 1, 1, 4), 3)])
def test_resize_then_conv_and_its_gradients_are_xlas(shape, D):
    """Odd and one-cell maps included: the phases need no even size."""
    out = _same_with_gradients(upsample2_conv3x3, _resize_conv, shape, D, sum(shape) + D)
    assert out == (shape[0], 2 * shape[1], 2 * shape[2], D)


def test_bad_shapes_and_modes_are_named():
    with pytest.raises(ValueError, match="even H and W"):
        conv3x3_s2(jnp.zeros((1, 5, 4, 2)), jnp.zeros((3, 3, 2, 3)))
    with pytest.raises(ValueError, match=r"\[3, 3, C, D\]"):
        conv3x3_s2(jnp.zeros((1, 4, 4, 2)), jnp.zeros((4, 4, 2, 3)))
    with pytest.raises(ValueError, match=r"\[3, 3, C, D\]"):
        upsample2_conv3x3(jnp.zeros((1, 4, 4, 2)), jnp.zeros((3, 3, 1, 3)))
    with pytest.raises(ValueError, match="stride=1, upsample=False"):
        PhaseConv(4).init(jax.random.key(0), jnp.zeros((1, 4, 4, 2)))
    with pytest.raises(ValueError, match="conv='folded'"):
        CBR(4, conv="folded").init(jax.random.key(0), jnp.zeros((1, 4, 4, 2)), True)
    with pytest.raises(ValueError, match="ModelConfig.g_conv"):
        dataclasses.replace(train.PRESETS["tiny"], g_conv="folded")


def test_an_odd_sized_input_stays_direct():
    """A stride-2 CBR given an odd-sized map convolves it directly, with the same parameter."""
    x = jnp.asarray(np.random.default_rng(1).normal(size=(2, 5, 6, 3)), jnp.float32)
    blocks = [CBR(4, stride=2, conv=c) for c in ("phases", "direct")]
    v = blocks[1].init(jax.random.key(0), x, True)
    (a, _), (b, _) = (m.apply(v, x, True, mutable=["batch_stats"]) for m in blocks)
    assert a.shape == (2, 3, 3, 4)
    np.testing.assert_array_equal(a, b)


O0 = {"xla_backend_optimization_level": 0}  # as train.init_state: the draws compile slowly


@functools.cache
def _g_programs(cfg):
    """The generator's init and its logits with their gradients to the parameters, compiled
    once a config: the configs two parametrisations share compile once."""
    G = train.generator(cfg)

    def logits_and_grads(v, q, m, z):
        def f(p):
            (_, lg), _ = G.apply({**v, "params": p}, q, m, z, train=True,
                                 mutable=["batch_stats"])
            w = jnp.linspace(-1.0, 1.0, lg.size).reshape(lg.shape)
            return jnp.sum(lg * w), lg
        (_, lg), g = jax.value_and_grad(f, has_aux=True)(v["params"])
        return lg, g

    return (jax.jit(G.init, compiler_options=O0),
            jax.jit(logits_and_grads, compiler_options=O0))


@pytest.mark.slow
@pytest.mark.parametrize("field,forms,kernel", [
    ("g_conv", ("phases", "direct"), "enc_0"),  # a kernel the form computes
    ("thin_conv", ("taps", "direct"), "enc_z"),  # models/thin_conv.py: the input CBRs, "out"
])
def test_generator_is_the_same_function_either_way(field, forms, kernel):
    """The tiny generator (one step) by phases and direct, and with its convs from and to
    one or two channels by taps and direct: the same parameters from the same key (so
    checkpoints load either way), the same logits, and the same gradients to its parameters,
    in float64."""
    cfg = dataclasses.replace(train.PRESETS["tiny"], T=1)  # one step: half the compile
    progs = [_g_programs(dataclasses.replace(cfg, **{field: c})) for c in forms]
    rng = np.random.default_rng(0)
    s = cfg.size
    q, m, z = (jnp.asarray(rng.random((3, s, s, c)), jnp.float32) for c in (2, 1, 1))
    vs = [init(jax.random.key(1), q, m, z) for init, _ in progs]
    assert jax.tree.structure(vs[0]) == jax.tree.structure(vs[1])
    for a, b in zip(jax.tree.leaves(vs[0]), jax.tree.leaves(vs[1]), strict=True):
        np.testing.assert_array_equal(a, b)
    with jax.enable_x64(True):
        v = train.astype(vs[0], np.float64)
        q64, m64 = q.astype(jnp.float64), m.astype(jnp.float64)
        (lg_a, g_a), (lg_b, g_b) = (f(v, q64, m64, z) for _, f in progs)
        assert lg_a.shape == (cfg.T, 3, s, s, 1)
        np.testing.assert_allclose(lg_a, lg_b, rtol=1e-12, atol=1e-12)
        for a, b in zip(jax.tree.leaves(g_a), jax.tree.leaves(g_b), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
        assert float(jnp.abs(g_a["step"][kernel]["Conv_0"]["kernel"]).max()) > 0
