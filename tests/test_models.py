"""The generator, the discriminators and the losses on the tiny preset."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgm_jax import train
from rgm_jax.models import HorizontalStep, sample_noise
from rgm_jax.train import losses

CFG = train.PRESETS["tiny"]
B = 3
S = CFG.size


@pytest.fixture(scope="module")
def inputs():
    k_m, k_q, k_z = jax.random.split(jax.random.key(0), 3)
    m = (jax.random.uniform(k_m, (B, S, S, 1)) > 0.8).astype(jnp.float32)
    q = (jax.random.uniform(k_q, (B, S, S, 2)) > 0.97).astype(jnp.float32)
    z = sample_noise(k_z, (B, S, S, 1), CFG.noise)
    return m, q, z


@pytest.fixture(scope="module")
def gen(inputs):
    m, q, z = inputs
    G = train.generator(CFG)
    st = train.init_state(jax.random.key(1), CFG)  # one compiled init, shared with test_train
    v = {"params": st.g_params, "batch_stats": st.g_stats}
    train_fn = jax.jit(lambda v, z: G.apply(v, q, m, z, train=True, mutable=["batch_stats"]))
    eval_fn = jax.jit(lambda v, z: G.apply(v, q, m, z, train=False, mutable=["batch_stats"]))
    return G, v, train_fn, eval_fn


def _max_diff(a, b):
    return max(
        float(jnp.abs(x - y).max())
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


def test_generator_outputs_all_steps_in_unit_range(gen, inputs):
    _, v, train_fn, eval_fn = gen
    z = inputs[2]
    for fn in (train_fn, eval_fn):
        (h, logits), _ = fn(v, z)
        assert h.shape == logits.shape == (CFG.T, B, S, S, 1)
        assert bool(jnp.all((h >= 0) & (h <= 1)))
        np.testing.assert_allclose(h, jax.nn.sigmoid(logits), atol=1e-6)


def test_batch_stats_change_in_train_mode_only(gen, inputs):
    _, v, train_fn, eval_fn = gen
    _, upd = train_fn(v, inputs[2])
    assert _max_diff(upd["batch_stats"], v["batch_stats"]) > 1e-4
    _, same = eval_fn(v, inputs[2])
    assert _max_diff(same["batch_stats"], v["batch_stats"]) == 0.0


def test_step_two_consumes_step_one(gen, inputs):
    """h_2 is one more horizontal pass whose input is h_1 and whose GRU states carry over."""
    G, v, _, eval_fn = gen
    m, q, z = inputs
    (h, _), _ = eval_fn(v, z)
    step = HorizontalStep(
        G.in_width, G.enc_widths, G.n_res, G.dec_widths, G.bn_momentum, train=False,
        stat_steps=G.T,
    )
    sv = {"params": v["params"]["step"], "batch_stats": v["batch_stats"]["step"]}
    C = G.enc_widths[-1]
    zero = jnp.zeros((B, S // 4, S // 4, C))
    carry, (h1, _) = step.apply(sv, (zero, zero, z), q, m, 0)
    np.testing.assert_allclose(carry[2], h1)
    _, (h2, _) = step.apply(sv, carry, q, m, 1)
    np.testing.assert_allclose(h[0], h1, atol=1e-6)
    np.testing.assert_allclose(h[1], h2, atol=1e-6)
    # feeding z again instead of h_1 gives something else: the input matters
    _, (h2_z, _) = step.apply(sv, (carry[0], carry[1], z), q, m, 1)
    assert float(jnp.abs(h2_z - h2).max()) > 1e-5


def test_noise_reaches_every_step_and_T1_is_one_pass(gen, inputs):
    G, v, _, eval_fn = gen
    m, q, z = inputs
    (h, _), _ = eval_fn(v, z)
    (h_other, _), _ = eval_fn(v, sample_noise(jax.random.key(9), z.shape, CFG.noise))
    diff = jnp.abs(h - h_other).max(axis=(1, 2, 3, 4))
    assert bool(jnp.all(diff > 1e-5)), diff  # z changes h_1 and, through it, h_2
    G1 = dataclasses.replace(G, steps=1, unroll=1)
    h1, _ = G1.apply(v, q, m, z, train=False)  # running fewer steps: the same first step
    assert h1.shape == (1, B, S, S, 1)
    np.testing.assert_allclose(h1[0], h[0], atol=1e-6)
    # one pass is straight-line code: a scan of length 1 is a while loop in XLA, whose
    # gradient XLA:CPU runs many times slower (the one-pass arm of the model study)
    grad = jax.grad(lambda p: G1.apply({**v, "params": p}, q, m, z, train=False)[0].sum())
    assert "while" not in jax.jit(grad).lower(v["params"]).as_text()


@pytest.fixture(scope="module")
def disc(inputs):
    m, q, _ = inputs
    D = train.discriminator(CFG)
    st = train.init_state(jax.random.key(2), CFG)
    return D, {"params": st.d1_params, "batch_stats": st.d1_stats}


def test_discriminator_shapes_and_gate(disc, inputs):
    D, v = disc
    m, q, _ = inputs
    h = jax.random.uniform(jax.random.key(3), (B, S, S, 1))
    assert jax.jit(lambda v: D.apply(v, h, m, train=False))(v).shape == (B,)
    gates = [x for p, x in jax.tree_util.tree_leaves_with_path(v["params"]) if "gamma" in str(p)]
    assert len(gates) == 3 and all(float(g) == 0.0 for g in gates)
    st = train.init_state(jax.random.key(2), CFG)  # D2 takes the 2-channel state
    v2 = {"params": st.d2_params, "batch_stats": st.d2_stats}
    assert jax.jit(lambda v: D.apply(v, h, q, train=False))(v2).shape == (B,)


@pytest.mark.slow
def test_stacked_call_equals_separate_calls(disc, inputs):
    """One call over G groups normalises each group by its own statistics."""
    D, v = disc
    m, _, _ = inputs
    v = {**v, "params": jax.tree.map(lambda p: p + 0.05, v["params"])}  # gamma != 0
    hs = jax.random.uniform(jax.random.key(4), (3, B, S, S, 1))
    stacked, upd = D.apply(
        v,
        hs.reshape(3 * B, S, S, 1),
        jnp.tile(m, (3, 1, 1, 1)),
        groups=3,
        mutable=["batch_stats"],
    )
    sep = [D.apply(v, hs[g], m, groups=1, mutable=["batch_stats"])[0] for g in range(3)]
    np.testing.assert_allclose(stacked, jnp.concatenate(sep), rtol=1e-4, atol=1e-4)
    assert _max_diff(upd["batch_stats"], v["batch_stats"]) > 0


def test_a_shared_condition_is_the_tiled_condition(disc, inputs):
    """One group's conditions (the branch run once, repeated) give the logits, the statistics
    update and the gradients (params and h) of the same conditions tiled over the groups."""
    D, v = disc
    m, _, _ = inputs
    v = {**v, "params": jax.tree.map(lambda p: p + 0.05, v["params"])}  # gamma != 0
    hs = jax.random.uniform(jax.random.key(5), (3 * B, S, S, 1))

    @jax.jit
    def run(params, h, cond):
        def f(params, h):
            lg, upd = D.apply({**v, "params": params}, h, cond, groups=3,
                              mutable=["batch_stats"])
            return jnp.sum(lg * jnp.arange(1.0, 3 * B + 1)), (lg, upd["batch_stats"])
        return jax.grad(f, argnums=(0, 1), has_aux=True)(params, h)

    (gp_s, gh_s), (lg_s, st_s) = run(v["params"], hs, m)
    (gp_t, gh_t), (lg_t, st_t) = run(v["params"], hs, jnp.tile(m, (3, 1, 1, 1)))
    np.testing.assert_allclose(lg_s, lg_t, rtol=1e-5, atol=1e-5)
    for a, b in zip(jax.tree.leaves((gp_s, gh_s, st_s)), jax.tree.leaves((gp_t, gh_t, st_t)),
                    strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)
    assert float(jnp.abs(gp_s["c_cblr0"]["Conv_0"]["kernel"]).max()) > 0  # the branch learns
    with pytest.raises(AssertionError):  # neither one group's nor one per sample
        D.apply(v, hs, m[:2], groups=3, mutable=["batch_stats"])


def _ls(x):  # log sigmoid by hand
    return -math.log1p(math.exp(-x))


def test_losses_by_hand():
    T, Bn = 3, 2
    f1 = np.array([[0.3, -1.0], [2.0, 0.5], [-0.7, 1.5]], np.float32)
    f2 = np.array([[1.1, 0.2], [-2.0, 0.4], [0.9, -0.3]], np.float32)
    real = np.array([1.2, -0.4], np.float32)
    w = [(i - 1) ** 2 / T**2 for i in range(1, T + 1)]
    assert w[0] == 0.0
    np.testing.assert_allclose(losses.step_weights(T), w, rtol=1e-6)
    sat = sum(
        w[i] * np.mean([_ls(-f1[i, b]) + _ls(-f2[i, b]) for b in range(Bn)]) for i in range(T)
    )
    nsat = sum(
        w[i] * np.mean([-_ls(f1[i, b]) - _ls(f2[i, b]) for b in range(Bn)]) for i in range(T)
    )
    np.testing.assert_allclose(losses.generator_adv_loss(f1, f2), sat, rtol=1e-5)
    np.testing.assert_allclose(losses.generator_adv_loss(f1, f2, saturating=False), nsat, rtol=1e-5)
    only_d1 = sum(w[i] * np.mean([_ls(-f1[i, b]) for b in range(Bn)]) for i in range(T))
    np.testing.assert_allclose(losses.generator_adv_loss(f1, f2, True, 1.0, 0.0), only_d1,
                               rtol=1e-5)

    def bce(x, t):
        return -(t * _ls(x) + (1 - t) * _ls(-x))

    d = (
        np.mean([bce(r, 0.9) for r in real])
        + sum(np.mean([bce(f1[i, b], 0.0) for b in range(Bn)]) for i in range(T)) / T
    )
    np.testing.assert_allclose(losses.discriminator_loss(real, f1, 0.9), d, rtol=1e-5)

    lg = np.array([0.5, -1.0, 2.0, 0.0], np.float32).reshape(2, 1, 2, 1, 1)  # T=2, B=1
    gt = np.array([1.0, 0.0], np.float32).reshape(1, 2, 1, 1)
    pix = np.mean([bce(0.5, 1), bce(-1.0, 0), bce(2.0, 1), bce(0.0, 0)])
    np.testing.assert_allclose(losses.pixel_loss(lg, gt), pix, rtol=1e-5)


def test_clip_bounds_every_discriminator_param(disc):
    _, v = disc
    big = jax.tree.map(lambda p: p * 100 + 1.0, v["params"])
    clipped = losses.clip_params(big, 0.05)
    assert all(float(jnp.abs(x).max()) <= np.float32(0.05) for x in jax.tree.leaves(clipped))
    assert all(
        x.shape == y.shape
        for x, y in zip(jax.tree.leaves(clipped), jax.tree.leaves(big), strict=True)
    )
