"""The train step on the tiny preset: no retrace, learning sanity, and the vmapped sweep."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgm_jax import train
from rgm_jax.train import sweep as sweep_lib

CFG = train.PRESETS["tiny"]
B = 4
S = CFG.size
# For programs a test compiles for itself alone: LLVM unoptimised compiles the tiny step
# faster and runs it slower, which a few steps do not notice
UNOPTIMISED = {**train.step_compiler_options(), "xla_backend_optimization_level": 0}


@pytest.fixture(scope="module")
def batch(tiny_batch):
    return {k: jnp.asarray(v) for k, v in tiny_batch.items()}


def test_train_step_runs_without_retracing(batch):
    """The state a step returns feeds the next step without a new trace: same tree, shapes,
    dtypes and weak types (``jax.typeof``, what the jit cache keys on), and the static config
    is the same object. A public check, with no new compilation of the step."""
    def sig(s):
        return jax.tree.structure(s), [jax.typeof(x) for x in jax.tree.leaves(s)]

    st, m1 = train.guarded_step_jit(train.init_state(jax.random.key(0), CFG), batch)
    before = sig(st)
    compiled = train.guarded_step_jit._cache_size()  # programs jit holds for the step
    st, m2 = train.guarded_step_jit(st, batch)
    assert train.guarded_step_jit._cache_size() == compiled, "the second step compiled anew"
    assert sig(st) == before and st.config is CFG
    assert int(st.step) == 2
    assert m2["h_mean"].shape == m2["d1_fake_t"].shape == (CFG.T,)
    for k, v in m2.items():
        assert bool(jnp.all(jnp.isfinite(v))), k
    for k in ("d1_real", "d1_fake", "d2_real", "d2_fake"):
        assert 0 < float(m2[k]) < 1
    bound = float(st.hyper.clip)
    for p in jax.tree.leaves((st.d1_params, st.d2_params)):
        assert float(jnp.abs(p).max()) <= bound


def test_pixel_loss_decreases(batch):
    hp = train.Hyper(lr_g=3e-3, pixel_weight=10.0)
    st = train.init_state(jax.random.key(1), CFG, hp)
    pix = []
    for _ in range(12):
        st, m = train.guarded_step_jit(st, batch)
        pix.append(float(m["pixel"]))
    assert np.mean(pix[-3:]) < 0.8 * pix[0], pix


@pytest.mark.slow
def test_sweep_member_matches_single_run(batch):
    # In float64 (as the data-parallel test, tests/test_sharded.py): the vmapped and the single
    # program sum in different orders, which float32 amplifies through the gradients'
    # cancellations and Adam's normalised step into differences of a good part of the learning
    # rate; in float64 summation order stays far below 1e-9, so that passes any order and fails
    # any other computation (docs/model.md, "Equivalence tests run in float64"). The member
    # strategy runs the single step's own program, so its members must be equal bit for bit:
    # on two threads (x64 set globally, which the threads see), in this thread (one worker),
    # and under ``jax.enable_x64``, a per-thread setting a worker thread would not see, so
    # ``sweep_step`` must keep the members in this thread (a thread would trace the step
    # without it, and fail on the float64 inputs). Two steps each: the second takes the
    # members the first kept.
    hypers = [
        train.Hyper(lr_g=1e-3, pixel_weight=1.0),
        train.Hyper(lr_g=2e-4, lr_d1=5e-4, real_target=1.0, clip=0.05),
        train.Hyper(lr_g=5e-4, lr_d2=1e-4, b1=0.9, pixel_weight=0.5),
    ]
    key = jax.random.key(7)
    # initialised in float32, as every run is, then cast: the float32 init is compiled once for
    # the suite, an init traced with x64 on would be another program
    ways = [("vmap", None, "context"), ("members", 2, "global"), ("members", 1, "context"),
            ("members", None, "context")]
    sweeps = [train.init_sweep(key, CFG, train.Hyper.stack(hypers)) for _ in ways]
    singles = [train.init_state(k, CFG, hp)
               for k, hp in zip(jax.random.split(key, 3), hypers, strict=True)]
    with jax.enable_x64(True):
        f64 = lambda t: train.astype(t, np.float64)  # noqa: E731
        b64 = f64(batch)
        want = []
        for st in singles:
            st = f64(st)
            for _ in range(2):  # the program the members strategy runs for each member
                st, m = train.train_step_jit(st, b64)
            want.append((st, m))
        assert not sweep_lib._threads_trace_as_the_caller()
    x64 = jax.config.jax_enable_x64
    for (strategy, workers, mode), sweep in zip(ways, sweeps, strict=True):
        how = f"{strategy}, workers={workers}, x64 {mode}"
        if mode == "global":
            jax.config.update("jax_enable_x64", True)
        try:
            with jax.enable_x64(True):
                sweep = f64(sweep)
                if mode == "global":
                    assert sweep_lib._threads_trace_as_the_caller()
                for _ in range(2):
                    sweep, sm = train.sweep_step(sweep, b64, strategy, workers=workers)
        finally:
            jax.config.update("jax_enable_x64", x64)
        with jax.enable_x64(True):  # indexing the members stays in float64
            assert sm["g_loss"].shape == (3,) and sm["g_loss"].dtype == jnp.float64, how
            check = (np.testing.assert_array_equal if strategy == "members" else
                     lambda a, b, err_msg: np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12,
                                                                      err_msg=err_msg))
            def compared(s):  # on the host: indexing there dispatches nothing
                return jax.device_get(jax.tree.leaves(
                    (s.g_params, s.d1_params, s.d2_params, s.g_stats, s.g_opt, s.step)))

            stacked = compared(sweep)
            for k, (st, m) in enumerate(want):
                for a, b in zip(compared(st), [x[k] for x in stacked], strict=True):
                    check(a, b, err_msg=how)
                for name in train.GUARDED:
                    check(m[name], sm[name][k], err_msg=f"{how}: {name}")
    fresh = train.init_sweep(key, CFG, train.Hyper.stack(hypers))
    with pytest.raises(ValueError, match="strategy='loop'"):
        train.sweep_step(fresh, batch, "loop")
    for strategy, workers in (("members", 0), ("vmap", 2)):
        with pytest.raises(ValueError, match=f"workers={workers}"):
            train.sweep_step(fresh, batch, strategy, workers=workers)
    assert train.sweep_strategy("cpu") == "members" and train.sweep_strategy("gpu") == "vmap"
    assert train.sweep_workers(1) == 1 and 1 <= train.sweep_workers(64) <= 64


@pytest.mark.slow
def test_batchnorm_in_closed_form_is_the_same_step(batch):
    """Two steps with BatchNorm's closed-form gradient (the default) and with JAX's derivative
    of its forward (``bn_grad="autodiff"``, the step before the closed form existed): the same
    losses, parameters, statistics and optimizer state, in float64 (the sweep test says why)."""
    # the reference first: train_step_jit donates the state, whose integer leaves (the cast
    # leaves them as they are) both runs share. The analytic step is the sweep test's program;
    # the reference compiles unoptimised, which changes float64 results far below the tolerance
    cfgs = (dataclasses.replace(CFG, bn_grad="autodiff"), CFG)
    steps = (jax.jit(train.train_step, compiler_options=UNOPTIMISED), train.train_step_jit)
    # one init for both (bn_grad does not change it), in float32 and then cast: the suite's
    # compiled init, where an init per config, or one traced with x64 on, would each be a
    # program of its own
    st0 = train.init_state(jax.random.key(11), CFG)
    out = []
    with jax.enable_x64(True):
        b64 = train.astype(batch, np.float64)
        for cfg, step in zip(cfgs, steps, strict=True):
            st = train.astype(st0.replace(config=cfg), np.float64)
            for _ in range(2):
                st, m = step(st, b64)
            out.append((st, m))
    (r, mr), (a, ma) = out
    pick = lambda s: (s.g_params, s.g_stats, s.d1_params, s.d1_stats,  # noqa: E731
                      s.d2_params, s.d2_stats, s.g_opt, s.d1_opt, s.d2_opt)
    for x, y in zip(jax.tree.leaves(pick(a)), jax.tree.leaves(pick(r)), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12)
    for name in train.GUARDED:
        np.testing.assert_allclose(ma[name], mr[name], rtol=1e-9, err_msg=name)
    assert not np.allclose(jax.tree.leaves(a.g_params)[0],  # the steps moved the params
                           jax.tree.leaves(st0.g_params)[0])
    assert r.config.bn_grad == "autodiff" and a.config.bn_grad == "analytic"


@pytest.mark.slow
def test_an_explicit_key_drives_the_noise(batch):
    st = train.init_state(jax.random.key(3), CFG)
    step = jax.jit(train.train_step, compiler_options=UNOPTIMISED)  # a program of its own
    a, _ = step(st, batch, jax.random.key(5))
    b, _ = step(st, batch, jax.random.key(5))
    c, _ = step(st, batch, jax.random.key(6))
    leaves = lambda s: jax.tree.leaves(s.g_params)  # noqa: E731
    assert all(np.array_equal(x, y) for x, y in zip(leaves(a), leaves(b), strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(leaves(a), leaves(c), strict=True))
    assert np.array_equal(jax.random.key_data(a.key), jax.random.key_data(st.key))  # untouched


def test_astype_casts_floats_only_and_names_a_missing_x64():
    st = train.init_state(jax.random.key(0), CFG)
    with pytest.raises(ValueError, match="jax_enable_x64"):
        train.astype(st, np.float64)
    with jax.enable_x64(True):
        s64 = train.astype(st, np.float64)
    kinds = {str(x.dtype) for x in jax.tree.leaves(s64)}
    assert kinds == {"float64", "int32", "key<fry>"}, kinds
    assert np.array_equal(jax.random.key_data(s64.key), jax.random.key_data(st.key))
    assert s64.config == st.config
