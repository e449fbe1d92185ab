"""Planning sharded over (forced) host devices equals planning on one device."""

import os
import subprocess
import sys
import textwrap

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


def test_sharded_planning_matches_one_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0 and "OK" in out.stdout, out.stderr[-3000:]
