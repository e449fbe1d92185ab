"""Planning and training sharded over (forced) host devices, and training over two processes,
equal planning and training on one device.

Every check here runs in other interpreters: each test's is a background job
(tests/conftest.py), run from the start of the session while the in-process tests go on."""

import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import numpy as np, jax
    from rgm_jax.planner import PlannerConfig, plan_batch
    assert len(jax.devices()) == 4, jax.devices()
    rng = np.random.default_rng(0)
    B = 6  # not a multiple of 4: the batch is padded and cut back
    occ = rng.random((B, 16, 16)) < 0.15
    occ[:, 1, 1] = occ[:, 14, 14] = False
    s, g = np.tile([1.5, 1.5], (B, 1)), np.tile([14.5, 14.5], (B, 1))
    cfg = PlannerConfig(iterations=200, max_nodes=256)
    for keys in (jax.random.split(jax.random.key(0), B),
                 jax.random.split(jax.random.key(1), (3, B))):
        one = jax.device_get(plan_batch(occ, s, g, None, keys, cfg, devices=1))
        four = jax.device_get(plan_batch(occ, s, g, None, keys, cfg, devices=4))
        assert one.cost.shape == four.cost.shape == keys.shape
        np.testing.assert_allclose(four.cost, one.cost, rtol=1e-5)
        np.testing.assert_array_equal(four.first_iter, one.first_iter)
        np.testing.assert_array_equal(four.nodes, one.nodes)
    print("OK")
""")


FOUR_DEVICES = "--xla_force_host_platform_device_count=4"
# For the training checks: they compare steps within tolerances that any summation order
# passes (float64; float32 forward losses at 1e-5), so LLVM unoptimised (a faster compile of
# each step program, slower steps, of which they run few) changes no outcome.
UNOPTIMISED = "--xla_backend_optimization_level=0"


def _on_four_devices(ctx, script: str, flags: str = "") -> None:
    """Run ``script`` in a fresh interpreter with 4 forced host devices and ``flags`` more
    XLA flags; it must print OK."""
    env = dict(os.environ, XLA_FLAGS=f"{FOUR_DEVICES} {flags}".strip(), JAX_PLATFORMS="cpu")
    p = ctx.popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE,
                  stderr=subprocess.PIPE, text=True)
    out, err = p.communicate(timeout=900)
    assert p.returncode == 0 and "OK" in out, err[-3000:]


def _planning(ctx):
    _on_four_devices(ctx, SCRIPT)


@pytest.mark.slow
@pytest.mark.background.with_args(_planning)
def test_sharded_planning_matches_one_device(background):
    background.result(_planning)


# The equivalence checks run in float64. In float32 the data-parallel and the one-device step
# differ in G's gradient far beyond float32 rounding on some CPUs, and which of the two is the
# less accurate depends on which reductions XLA:CPU hands to YNNPACK; in float64 summation
# order stays orders of magnitude below 1e-9, so that tolerance passes any order and fails any
# different computation (measured: experiments/results/f32_equivalence.md, docs/model.md
# "Equivalence tests run in float64").
TRAIN_SCRIPT = textwrap.dedent("""
    import numpy as np, jax
    import jax.numpy as jnp
    jax.config.update("jax_enable_x64", True)
    import flax.linen as nn
    from rgm_jax import train
    from rgm_jax.train import distributed
    assert len(jax.devices()) == 4, jax.devices()
    cfg, B = train.PRESETS["tiny"], 8
    rng = np.random.default_rng(0)
    batch = dict(map=(rng.random((B, 32, 32, 1)) > 0.8).astype(np.float32),
                 state=(rng.random((B, 32, 32, 2)) > 0.98).astype(np.float32),
                 heuristic=(rng.random((B, 32, 32, 1)) > 0.7).astype(np.float32))
    hp = train.Hyper(pixel_weight=1.0)  # Adam's default eps: float64 needs no larger one
    fresh = lambda: train.init_state(jax.random.key(0), cfg, hp)  # steps donate their input
    mesh = distributed.data_mesh(4)
    step4 = distributed.sharded_step(mesh)
    f64 = lambda t: train.astype(t, np.float64)

    def run(step, state, batch, n=2):
        out = []
        for _ in range(n):
            state, m = step(state, batch)
            out.append(jax.device_get((state, m)))
        return out

    def assert_same(want, got, what):
        for i, ((sw, mw), (sg, mg)) in enumerate(zip(want, got, strict=True)):
            for k in train.GUARDED:  # losses and, before the optimiser, the gradient norms
                np.testing.assert_allclose(mg[k], mw[k], rtol=1e-9,
                                           err_msg=f"{what} {k} at step {i + 1}")
            for name in ("g_params", "g_stats", "d1_params", "d1_stats", "d2_params", "d2_stats",
                         "g_opt", "d1_opt", "d2_opt"):
                pairs = zip(jax.tree.leaves(getattr(sw, name)), jax.tree.leaves(getattr(sg, name)),
                            strict=True)
                for a, b in pairs:
                    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12,
                                               err_msg=f"{what} {name} after step {i + 1}")

    def must_differ(want, got, what):
        try:
            assert_same(want, got, what)
        except AssertionError:
            return
        raise SystemExit(f"the check cannot tell {what} from the one-device step")

    one = run(train.guarded_step_jit, f64(fresh()), f64(batch))
    s4, b4 = distributed.put(f64(fresh()), f64(batch), mesh)
    assert len(b4["map"].sharding.device_set) == 4
    four = run(step4, s4, b4)
    assert four[-1][0].g_params["step"]["out"]["kernel"].dtype == np.float64
    assert_same(one, four, "four devices")

    # The check tells a real difference from summation order: BatchNorm statistics left per
    # device, computed here on one device (each quarter of the batch normalised by its own
    # statistics: what such a data-parallel step computes). The generator's per-step
    # BatchNorm (models/per_step.py) is swapped for this variant while the step is traced.
    from rgm_jax.models import generator as gen_mod

    class QuarterBatchNorm(nn.Module):  # StepBatchNorm's fields and names, per-quarter stats
        stat_steps: int = 0
        affine_steps: int = 0
        momentum: float = 0.9
        epsilon: float = 1e-5
        grad: str = "analytic"
        @nn.compact
        def __call__(self, x, t, train):
            C, ns, na = x.shape[-1], self.stat_steps, self.affine_steps
            row = lambda v, n: v[jnp.minimum(t, n - 1)] if n else v  # noqa: E731
            mean_v = self.variable("batch_stats", "mean", jnp.zeros, (ns, C) if ns else (C,))
            var_v = self.variable("batch_stats", "var", jnp.ones, (ns, C) if ns else (C,))
            scale = row(self.param("scale", nn.initializers.ones, (na, C) if na else (C,)), na)
            bias = row(self.param("bias", nn.initializers.zeros, (na, C) if na else (C,)), na)
            if not train:
                y = (x - row(mean_v.value, ns)) * jax.lax.rsqrt(row(var_v.value, ns) + 1e-5)
                return y * scale + bias
            xg = x.reshape((4, -1) + x.shape[1:])
            mean = xg.mean(axis=(1, 2, 3), keepdims=True)
            var = ((xg - mean) ** 2).mean(axis=(1, 2, 3), keepdims=True)
            if not self.is_initializing():
                m, i = self.momentum, jnp.minimum(t, max(ns, 1) - 1)
                def move(v, new):
                    return v.at[i].set(m * v[i] + (1 - m) * new) if ns else m * v + (1 - m) * new
                mean_v.value = move(mean_v.value, mean.mean((0, 1, 2, 3)))
                var_v.value = move(var_v.value, var.mean((0, 1, 2, 3)))
            y = (xg - mean) * jax.lax.rsqrt(var + 1e-5)
            return y.reshape(x.shape) * scale + bias

    step_bn, gen_mod.StepBatchNorm = gen_mod.StepBatchNorm, QuarterBatchNorm
    per_device = jax.jit(lambda s, b: train.guarded_train_step(s, b))  # a fresh trace
    must_differ(one, run(per_device, f64(fresh()), f64(batch)), "per-device BatchNorm statistics")
    gen_mod.StepBatchNorm = step_bn

    # float32, as users train: the sharded program's first losses (forward passes, well
    # conditioned, unlike the gradients) against the float64 ones
    _, m4 = step4(*distributed.put(fresh(), batch, mesh))
    for k in ("g_loss", "d1_loss", "d2_loss"):
        np.testing.assert_allclose(m4[k], one[0][1][k], rtol=1e-5, err_msg=k)
    print("OK")
""")


def _training(ctx):
    _on_four_devices(ctx, TRAIN_SCRIPT, UNOPTIMISED)


@pytest.mark.slow
@pytest.mark.background.with_args(_training)
def test_data_parallel_train_step_matches_one_device(background):
    background.result(_training)


# The two-process run's one-device reference (the same initial state, batch and two steps), in
# an interpreter of its own so that it runs in the background too. It runs under
# TRAIN_SCRIPT's XLA flags: its step is then the very program TRAIN_SCRIPT's one-device steps
# compiled (the same shapes and options; the hyperparameters and the batch are arguments), which
# the session's compilation cache (tests/conftest.py) holds when that job ran first.
ONE_DEVICE = textwrap.dedent("""
    import sys
    import numpy as np, jax
    jax.config.update("jax_enable_x64", True)  # float64, as TRAIN_SCRIPT and for the same reason
    sys.path.insert(0, sys.argv[1])
    from multihost_step import HYPER, global_batch
    from rgm_jax import train
    cfg = train.PRESETS["tiny"]
    f64 = lambda t: train.astype(t, np.float64)
    state = f64(train.init_state(jax.random.key(0), cfg, train.Hyper(**HYPER)))
    batch = f64(global_batch(8, cfg.size))
    for _ in range(2):
        state, m = train.guarded_step_jit(state, batch)
    np.savez(sys.argv[2], *[np.asarray(w) for w in jax.tree.leaves(state.g_params)],
             g_loss=np.asarray(m["g_loss"]))
""")


def _two_processes(ctx):
    """experiments/multihost_step.py as two processes (CPU, gloo), then the same steps on one
    device; ``(two-process npz, one-device npz)``."""
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=UNOPTIMISED)
    cmd = [sys.executable, str(ROOT / "experiments" / "multihost_step.py"), "--coordinator",
           f"localhost:{port}", "--processes", "2", "--float64", "--out", str(ctx.tmp / "p.npz")]
    procs = [ctx.popen([*cmd, "--id", str(i)], env=env, stdout=subprocess.PIPE,
                       stderr=subprocess.STDOUT, text=True) for i in range(2)]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), outs[0][-2000:] + outs[1][-2000:]
    assert all("2 devices (1 local)" in o for o in outs)
    env = dict(env, XLA_FLAGS=f"{FOUR_DEVICES} {UNOPTIMISED}")  # TRAIN_SCRIPT's
    one = ctx.popen([sys.executable, "-c", ONE_DEVICE, str(ROOT / "experiments"),
                     str(ctx.tmp / "one.npz")], env=env, stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE, text=True)
    err = one.communicate(timeout=600)[1]
    assert one.returncode == 0, err[-3000:]
    return ctx.tmp / "p.npz", ctx.tmp / "one.npz"


@pytest.mark.slow
@pytest.mark.background.with_args(_two_processes)
def test_two_processes_with_jax_distributed_match_one_device(background):
    """experiments/multihost_step.py as two processes against one device."""
    two, one = (np.load(f) for f in background.result(_two_processes))
    n = len(one.files) - 1  # G's parameters, then the loss
    assert n > 0 and len(two.files) == n + 1
    for i in range(n):
        assert two[f"arr_{i}"].dtype == np.float64
        np.testing.assert_allclose(two[f"arr_{i}"], one[f"arr_{i}"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(two["g_loss"], one["g_loss"], rtol=1e-9)
