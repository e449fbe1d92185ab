"""A worked multi-host example: the data-parallel train step across processes with
``jax.distributed``, the same ``distributed.sharded_step`` as on one host.

Run one process per host (here: two on one machine, CPU collectives over gloo):

    python experiments/multihost_step.py --coordinator localhost:12357 --processes 2 --id 0 &
    python experiments/multihost_step.py --coordinator localhost:12357 --processes 2 --id 1

On GPU hosts use each host's address for --coordinator (the first host's) and drop nothing
else: ``jax.distributed.initialize`` finds the local GPUs, the mesh spans every process's
devices, and XLA's collectives go over NCCL. Every process builds the same global batch (same
seed) and ``jax.device_put`` keeps only its own devices' rows, so no process needs the
others' data. Process 0 writes the final parameters to ``--out`` (``.npz``) for comparison;
``--float64`` runs the step in float64 (``jax_enable_x64``), as the test that compares it with
one device does: in float32 summation order alone can move a parameter by a good part of the
learning rate (docs/model.md, "Equivalence tests").
"""

from __future__ import annotations

import argparse

import jax
import numpy as np


def global_batch(B: int, s: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return dict(map=(rng.random((B, s, s, 1)) > 0.8).astype(np.float32),
                state=(rng.random((B, s, s, 2)) > 0.98).astype(np.float32),
                heuristic=(rng.random((B, s, s, 1)) > 0.7).astype(np.float32))


HYPER = dict(pixel_weight=1.0)  # the run's Hyper fields, shared with the test


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--coordinator", required=True, help="HOST:PORT of process 0")
    ap.add_argument("--processes", type=int, required=True)
    ap.add_argument("--id", type=int, required=True)
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--batch", type=int, default=8, help="global batch")
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--out", default="multihost_params.npz")
    ap.add_argument("--float64", action="store_true", help="state and batch in float64")
    a = ap.parse_args(argv)
    if a.float64:
        jax.config.update("jax_enable_x64", True)
    # CPU devices need gloo for cross-process collectives (GPUs use NCCL; this is ignored
    # there); set before initialize, which must come before anything touches a backend
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(a.coordinator, num_processes=a.processes, process_id=a.id)

    from rgm_jax import train
    from rgm_jax.train import distributed

    cfg = train.PRESETS[a.preset]
    mesh = distributed.data_mesh()  # every process's devices
    dtype = np.float64 if a.float64 else np.float32
    state = train.astype(train.init_state(jax.random.key(0), cfg, train.Hyper(**HYPER)), dtype)
    state, batch = distributed.put(state, train.astype(global_batch(a.batch, cfg.size), dtype),
                                   mesh)
    step = distributed.sharded_step(mesh)
    for _ in range(a.steps):
        state, m = step(state, batch)
    print(f"process {a.id}/{a.processes}: {len(jax.devices())} devices "
          f"({len(jax.local_devices())} local), g_loss {float(m['g_loss']):.6f}", flush=True)
    if a.id == 0:  # the state is replicated: every process holds all of it
        leaves = [np.asarray(x.addressable_data(0)) for x in jax.tree.leaves(state.g_params)]
        np.savez(a.out, *leaves, g_loss=np.asarray(m["g_loss"].addressable_data(0)))
    jax.distributed.shutdown()


if __name__ == "__main__":
    main()
