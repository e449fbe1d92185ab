"""Data-parallel training on JAX's SPMD engine: one jitted train step, shardings on its inputs.

The state is replicated, the batch split along axis 0 over a 1-D ``("data",)`` mesh; XLA inserts
the cross-device reductions. (How the process sees the machine's cores, and asking XLA for one
CPU device per core, is ``rgm_jax.machine.split_cpu_into_devices``.)
"""

from __future__ import annotations


def data_mesh(devices: int | None = None):
    """A 1-D ``Mesh`` named ``("data",)`` over the first ``devices`` of ``jax.devices()``
    (default: all; on several hosts, after ``jax.distributed.initialize()``, all of theirs)."""
    import jax
    import numpy as np
    from jax.sharding import Mesh

    n = len(jax.devices()) if devices is None else devices
    if not 1 <= n <= len(jax.devices()):
        raise ValueError(f"devices={devices}: must be between 1 and the {len(jax.devices())} "
                         "available")
    return Mesh(np.array(jax.devices()[:n]), ("data",))


def shardings(mesh):
    """(replicated, batch-sharded) ``NamedSharding`` s: the state is replicated (every device
    holds the model: it is small next to the activations), the batch split along axis 0."""
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as P

    return NamedSharding(mesh, P()), NamedSharding(mesh, P("data"))


def sharded_step(mesh):
    """``train.guarded_train_step`` jitted for ``mesh``: the same function as on one device;
    XLA inserts the cross-device reductions (the gradient means and the BatchNorm statistics
    over the global batch), so the new state equals the single-device one on the same global
    batch to float tolerance. State donated."""
    import jax

    from rgm_jax.train.step import guarded_train_step, step_compiler_options

    rep, dat = shardings(mesh)
    return jax.jit(guarded_train_step, in_shardings=(rep, dat),
                   out_shardings=(rep, rep), donate_argnums=0,
                   compiler_options=step_compiler_options())


def put(state, batch, mesh):
    """Place a state (replicated) and/or a batch (split along axis 0) on ``mesh``; either may
    be None. The batch's leading size must divide by the mesh size."""
    import jax

    rep, dat = shardings(mesh)
    n = mesh.devices.size
    place = jax.device_put if jax.process_count() == 1 else _put_global
    if batch is not None:
        B = len(next(iter(batch.values())))
        if B % n:
            raise ValueError(f"batch size {B} does not divide over {n} devices")
        batch = place(batch, dat)
    return (None if state is None else place(state, rep)), batch


def _put_global(tree, sharding):
    """``device_put`` for a mesh that spans other processes' devices: every process holds the
    same global values and keeps the pieces of its own devices (``jax.distributed``)."""
    import jax
    import numpy as np

    def one(x):
        is_key = jax.dtypes.issubdtype(getattr(x, "dtype", None), jax.dtypes.prng_key)
        v = np.asarray(jax.random.key_data(x) if is_key else x)
        a = jax.make_array_from_callback(v.shape, sharding, lambda idx: v[idx])
        return jax.random.wrap_key_data(a, impl=jax.random.key_impl(x)) if is_key else a

    return jax.tree.map(one, tree)
