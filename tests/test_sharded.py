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


def _on_four_devices(script: str) -> None:
    """Run ``script`` in a fresh interpreter with 4 forced host devices; it must print OK."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0 and "OK" in out.stdout, out.stderr[-3000:]


def test_sharded_planning_matches_one_device():
    _on_four_devices(SCRIPT)


TRAIN_SCRIPT = textwrap.dedent("""
    import numpy as np, jax, jax.numpy as jnp
    from rgm_jax import distributed, train
    assert len(jax.devices()) == 4, jax.devices()
    cfg, B = train.PRESETS["tiny"], 8
    rng = np.random.default_rng(0)
    batch = dict(map=(rng.random((B, 32, 32, 1)) > 0.8).astype(np.float32),
                 state=(rng.random((B, 32, 32, 2)) > 0.98).astype(np.float32),
                 heuristic=(rng.random((B, 32, 32, 1)) > 0.7).astype(np.float32))
    hp = train.Hyper(pixel_weight=1.0, eps=1e-4)  # eps: see test_sweep_member_matches_single_run
    one = train.init_state(jax.random.key(0), cfg, hp)
    mesh = distributed.data_mesh(4)
    four, b4 = distributed.put(train.init_state(jax.random.key(0), cfg, hp), batch, mesh)
    step4 = distributed.sharded_step(mesh)
    assert len(b4["map"].sharding.device_set) == 4
    for _ in range(2):
        one, m1 = train.guarded_step_jit(one, batch)
        four, m4 = step4(four, b4)
    assert four.g_params["step"]["out"]["kernel"].sharding.is_fully_replicated
    for name in ("g_params", "g_stats", "d1_params", "d2_params", "d1_stats"):
        for a, b in zip(jax.tree.leaves(getattr(one, name)), jax.tree.leaves(getattr(four, name)),
                        strict=True):
            np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-4, atol=1e-5,
                                       err_msg=name)
    np.testing.assert_allclose(m4["g_loss"], m1["g_loss"], rtol=1e-4)
    print("OK")
""")


def test_data_parallel_train_step_matches_one_device():
    _on_four_devices(TRAIN_SCRIPT)


def test_two_processes_with_jax_distributed_match_one_device(tmp_path):
    """experiments/multihost_step.py as two processes (CPU, gloo) against one device here."""
    import socket
    from pathlib import Path

    import jax
    import numpy as np

    from rgm_jax import train

    root = Path(__file__).resolve().parents[1]
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS="")
    cmd = [sys.executable, str(root / "experiments" / "multihost_step.py"), "--coordinator",
           f"localhost:{port}", "--processes", "2", "--out", str(tmp_path / "p.npz")]
    procs = [subprocess.Popen([*cmd, "--id", str(i)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for i in range(2)]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), outs[0][-2000:] + outs[1][-2000:]
    assert all("2 devices (1 local)" in o for o in outs)

    sys.path.insert(0, str(root / "experiments"))
    from multihost_step import global_batch

    cfg = train.PRESETS["tiny"]
    state = train.init_state(jax.random.key(0), cfg, train.Hyper(pixel_weight=1.0, eps=1e-4))
    batch = global_batch(8, cfg.size)
    for _ in range(2):
        state, m = train.guarded_step_jit(state, batch)
    got = np.load(tmp_path / "p.npz")
    want = jax.tree.leaves(state.g_params)
    for i, w in enumerate(want):
        np.testing.assert_allclose(got[f"arr_{i}"], np.asarray(w), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(got["g_loss"], m["g_loss"], rtol=1e-4)
