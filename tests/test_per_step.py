"""Per-step BatchNorm statistics and per-step GRU weights of the generator (tiny sizes)."""

import dataclasses
import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgm_jax import train
from rgm_jax.models import sample_noise
from rgm_jax.models.per_step import StepBatchNorm

CFG = train.PRESETS["tiny"]
S = CFG.size


@functools.cache
def _initial_state(step_stats: bool) -> train.TrainState:
    """The tiny preset's initial state, with per-step or shared statistics, made once for the
    module (each layout of the statistics is one compilation of the init). Read only."""
    # CFG itself, not an equal copy: the compiled init hands back the config object it was
    # traced with, and tests/test_train.py checks that a step keeps the very object it got
    cfg = CFG if step_stats == CFG.step_stats else dataclasses.replace(CFG, step_stats=step_stats)
    return train.init_state(jax.random.key(0), cfg)


def _x(key, shape=(4, 6, 6, 5)):
    return 3.0 * jax.random.normal(key, shape) + 1.0


def test_shared_step_batchnorm_is_flax_batchnorm():
    """With no per-step rows StepBatchNorm computes what nn.BatchNorm computes: the same
    variables at init, train-mode output and statistic update, eval-mode output."""
    x = _x(jax.random.key(0))
    ours, ref = StepBatchNorm(momentum=0.8), nn.BatchNorm(momentum=0.8)
    v_o = ours.init(jax.random.key(1), x, 0, False)
    v_r = ref.init(jax.random.key(1), x, use_running_average=True)
    assert jax.tree.map(jnp.shape, v_o) == jax.tree.map(jnp.shape, v_r)
    y_o, u_o = ours.apply(v_o, x, 0, True, mutable=["batch_stats"])
    y_r, u_r = ref.apply(v_r, x, use_running_average=False, mutable=["batch_stats"])
    np.testing.assert_allclose(y_o, y_r, atol=1e-5)
    for a, b in zip(jax.tree.leaves(u_o), jax.tree.leaves(u_r), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    x2 = _x(jax.random.key(2))
    e_o = ours.apply({**v_o, **u_o}, x2, 0, False)
    e_r = ref.apply({**v_r, **u_r}, x2, use_running_average=True)
    np.testing.assert_allclose(e_o, e_r, atol=1e-5)


def test_step_batchnorm_moves_only_row_t_and_reads_the_last_row_past_it():
    x = _x(jax.random.key(3))
    bn = StepBatchNorm(stat_steps=3, momentum=0.5)
    v = bn.init(jax.random.key(0), x, 0, False)
    _, u = bn.apply(v, x, 1, True, mutable=["batch_stats"])
    mean = u["batch_stats"]["mean"]
    assert mean.shape == (3, 5)
    np.testing.assert_array_equal(mean[0], 0.0)
    np.testing.assert_array_equal(mean[2], 0.0)
    np.testing.assert_allclose(mean[1], 0.5 * x.mean((0, 1, 2)), rtol=1e-5)
    # step 7 of a 3-row layer normalises with row 2, which is still the initial (0, 1)
    stats = {"mean": u["batch_stats"]["mean"], "var": u["batch_stats"]["var"]}
    y = bn.apply({**v, "batch_stats": stats}, x, 7, False)
    np.testing.assert_allclose(y, x / np.sqrt(1 + 1e-5), rtol=1e-5)


def _settle(G, v, q, m, z, n):
    """n train-mode passes on one batch with the params fixed: only the statistics move."""
    def body(_, stats):
        _, upd = G.apply({"params": v["params"], "batch_stats": stats}, q, m, z, train=True,
                         mutable=["batch_stats"])
        return upd["batch_stats"]

    return jax.lax.fori_loop(0, n, body, v["batch_stats"])


def _problems(key, B):
    k_m, k_q, k_z = jax.random.split(key, 3)
    m = (jax.random.uniform(k_m, (B, S, S, 1)) > 0.8).astype(jnp.float32)
    q = (jax.random.uniform(k_q, (B, S, S, 2)) > 0.97).astype(jnp.float32)
    return m, q, jax.random.uniform(k_z, (B, S, S, 1))


def _gaps(step_stats: bool) -> tuple[float, float]:
    """Mean |train-mode h - eval-mode h| on the batch the statistics settled on, and on a
    held-out batch, for a tiny generator at its initial params."""
    cfg = dataclasses.replace(CFG, step_stats=step_stats, bn_momentum=0.5)
    G = train.generator(cfg)
    st = _initial_state(step_stats)  # the momentum moves statistics; the init is the same
    v = {"params": st.g_params, "batch_stats": st.g_stats}
    m, q, z = _problems(jax.random.key(1), 64)
    stats = jax.jit(_settle, static_argnums=(0, 5))(G, v, q, m, z, 40)
    v_set = {"params": v["params"], "batch_stats": stats}

    @jax.jit
    def gap(v_set, q, m, z):
        (h_tr, _), _ = G.apply(v_set, q, m, z, train=True, mutable=["batch_stats"])
        h_ev, _ = G.apply(v_set, q, m, z, train=False)
        return jnp.abs(h_tr - h_ev).mean()

    mh, qh, zh = _problems(jax.random.key(2), 64)
    return float(gap(v_set, q, m, z)), float(gap(v_set, qh, mh, zh))


@pytest.mark.slow
def test_eval_mode_is_train_mode_once_statistics_settle():
    """Running averages settled on one batch: with per-step statistics eval mode gives train
    mode's output on that batch (to float32) and close to it on a held-out batch from the
    same distribution; with one set shared by all steps (step 1 sees noise, step 2 sees h)
    eval mode misses on both, by several times the per-step gap."""
    seen, held_out = _gaps(True)
    seen_shared, held_out_shared = _gaps(False)
    assert seen < 1e-4, seen
    assert seen_shared > 0.01, seen_shared
    assert held_out < 0.5 * held_out_shared, (held_out, held_out_shared)


@pytest.mark.slow
def test_per_step_gru_rows_and_inference_past_T():
    """step_gru: the GRU blocks hold T rows of weights (drawn independently), nothing else
    does; running more steps than T keeps the first T outputs and reuses the last row."""
    cfg = dataclasses.replace(CFG, step_gru=True)
    st = train.init_state(jax.random.key(0), cfg)
    shared = _initial_state(True)
    p, p0 = st.g_params["step"], shared.g_params["step"]
    for name in ("gru1", "gru2"):
        k = p[name]["gates"]["kernel"]
        assert k.shape == (CFG.T, *p0[name]["gates"]["kernel"].shape)
        assert float(jnp.abs(k[0] - k[1]).max()) > 1e-3
        assert p[name]["candidate"]["BatchNorm_0"]["scale"].shape[0] == CFG.T
    for name in p0:
        if name not in ("gru1", "gru2"):
            assert jax.tree.map(jnp.shape, p[name]) == jax.tree.map(jnp.shape, p0[name])
    gru = sum(train.param_count(p0[n]) for n in ("gru1", "gru2"))
    assert train.param_count(st.g_params) == train.param_count(shared.g_params) + (
        CFG.T - 1) * gru
    m, q, _ = _problems(jax.random.key(4), 2)
    h = train.generate(st, m, q, jax.random.key(5))
    h_more = train.generate(st, m, q, jax.random.key(5), steps=CFG.T + 2)
    assert h.shape[0] == CFG.T and h_more.shape[0] == CFG.T + 2
    np.testing.assert_allclose(h_more[: CFG.T], h, atol=1e-6)
    assert float(jnp.abs(h_more[CFG.T] - h_more[CFG.T - 1]).max()) > 1e-6


def test_configs_saved_before_per_step_statistics_load_as_shared():
    d = CFG.to_json()
    assert train.ModelConfig.from_json(d) == CFG and CFG.step_stats
    old = {k: v for k, v in d.items() if k not in ("step_stats", "step_gru", "T_infer")}
    assert train.ModelConfig.from_json(old) == dataclasses.replace(CFG, step_stats=False)
    with pytest.raises(ValueError, match="T_infer"):
        dataclasses.replace(CFG, T_infer=CFG.T - 1)


@pytest.mark.slow
def test_recomputed_statistics_make_eval_mode_train_mode_on_their_batch():
    """recompute_stats on one batch: eval mode then normalises every step exactly as train
    mode does on that batch. Shared statistics are refused by name."""
    st = _initial_state(True)
    m, q, _ = _problems(jax.random.key(1), 16)
    b = dict(map=m, state=q, heuristic=jnp.zeros_like(m))
    new = train.recompute_stats(st, jax.tree.map(lambda x: x[None], b), jax.random.key(2))
    # the noise recompute_stats drew for its one batch
    z = sample_noise(jax.random.split(jax.random.key(2), 1)[0], m.shape, CFG.noise)
    G = train.generator(CFG)
    v = {"params": new.g_params, "batch_stats": new.g_stats}
    (h_tr, _), _ = G.apply(v, q, m, z, train=True, mutable=["batch_stats"])
    h_ev, _ = G.apply(v, q, m, z, train=False)
    assert float(jnp.abs(h_tr - h_ev).max()) < 1e-4
    h_old, _ = G.apply({"params": st.g_params, "batch_stats": st.g_stats}, q, m, z, train=False)
    assert float(jnp.abs(h_tr - h_old).max()) > 1e-2  # the initial statistics were not it
    shared = _initial_state(False)
    with pytest.raises(ValueError, match="step_stats=False"):
        train.recompute_stats(shared, jax.tree.map(lambda x: x[None], b), jax.random.key(2))
