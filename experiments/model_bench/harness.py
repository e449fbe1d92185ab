"""What the model benchmarks share: the batch they step on, how they compile and time a step,
the sweep strategies timed against sequential steps, and where they write.

Imported by the scripts beside it, by ``torch_peer`` (whose peer steps on the same batch) and by
``experiments/gpu_check.py``. It imports no benchmark script, so none of them import each other
through it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parents[1] / "results"  # experiments/results


def synthetic_batch(B: int, s: int, seed: int = 0) -> dict:
    """Random occupancy, a 3 x 3 start and goal square, a diagonal band heuristic on free cells."""
    rng = np.random.default_rng(seed)
    occ = (rng.random((B, s, s, 1)) < 0.2).astype(np.float32)
    q = np.zeros((B, s, s, 2), np.float32)
    q[:, 3:6, 3:6, 0] = 1
    q[:, -6:-3, -6:-3, 1] = 1
    i = np.arange(s)
    band = (np.abs(i[:, None] - i[None, :]) <= 2).astype(np.float32)[None, :, :, None]
    return dict(map=occ, state=q, heuristic=band * (1 - occ))


def _cost(lowered_or_compiled) -> dict:
    ca = lowered_or_compiled.cost_analysis()
    if isinstance(ca, list | tuple):  # older jax: one dict per computation
        ca = ca[0] if ca else {}
    return {k: float(ca[k]) if ca and k in ca else None for k in ("flops", "bytes accessed")}


def compile_and_time(fn, state, batch, steps: int) -> dict:
    """Lower + compile (timed apart), XLA's cost analysis, then one warm-up step and ``steps``
    timed ones through the compiled executable (the state is donated and threaded on)."""
    t0 = time.perf_counter()
    lowered = fn.lower(state, batch)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    cost = _cost(compiled)
    mem = compiled.memory_analysis()  # XLA's own accounting: what a device must hold
    mem = {k: int(getattr(mem, k)) for k in ("argument_size_in_bytes", "output_size_in_bytes",
                                             "temp_size_in_bytes", "alias_size_in_bytes")
           if mem is not None and hasattr(mem, k)}
    return dict(
        flops_per_step=cost["flops"],
        flops_per_step_unoptimized_hlo=_cost(lowered)["flops"],  # a cross-check
        bytes_accessed_per_step=cost["bytes accessed"],
        hlo_while_loops=compiled.as_text().count(" while("),  # threefry's; the scan is unrolled
        xla_memory=mem,
        compile=dict(lower_s=t1 - t0, compile_s=t2 - t1, total_s=t2 - t0),
        **_time_calls(compiled, state, batch, steps),
    )


def _time_calls(fn, state, batch, steps: int) -> dict:
    """The first call of ``fn`` (a compile, unless ``fn`` is a compiled executable) and the
    median of ``steps`` more, the state threaded on. ``fn`` need not be one compiled program
    (``sweep_step``'s member strategy is not)."""
    import jax

    ts = []
    for _ in range(steps + 1):
        t = time.perf_counter()
        state, m = fn(state, batch)
        jax.block_until_ready((state, m))
        ts.append(time.perf_counter() - t)
    return dict(warmup_step_s=ts[0], step_s=float(np.median(ts[1:])))


def time_sweep_strategies(cfg, batch, K: int, steps: int):
    """A K-member sweep (learning rates ``1e-4 * 2**k``) stepped by each strategy of
    ``train.sweep_step``, each from a fresh stacked state, and the same K members stepped one
    after another by ``train.train_step_jit`` as K separate states (the baseline). The members
    strategy (``train.sweep_workers(K)`` threads, and one: the members one after another, the
    threads' share shown apart) and the baseline alternate step by step, so the machine's
    drift hits them alike. Returns (the stacked hypers, strategy, ``"members_1_worker"`` or
    ``"sequential"`` -> a dict with ``step_s``, the median seconds to step all K members once;
    ``"members"`` also with its ``workers``)."""
    import jax

    from rgm_jax import train

    hypers = train.Hyper.stack([train.Hyper(lr_g=1e-4 * 2**i) for i in range(K)])
    init = lambda: train.init_sweep(jax.random.key(1), cfg, hypers)  # noqa: E731
    by = {"vmap": compile_and_time(train.sweep_step_vmap, init(), batch, steps)}
    first = init()  # stepped by the members strategy, which does not donate its stacked input
    seq = [jax.tree.map(lambda x, k=k: x[k], first) for k in range(K)]  # copies of the members
    runs = {"members": [first, None], "members_1_worker": [init(), 1]}
    ts = {"members": [], "members_1_worker": [], "sequential": []}
    for _ in range(steps + 1):  # the first of each compiles or warms up
        for name, (sweep, workers) in runs.items():
            t = time.perf_counter()
            sweep, m = train.sweep_step(sweep, batch, "members", workers=workers)
            jax.block_until_ready((sweep, m))
            ts[name].append(time.perf_counter() - t)
            runs[name][0] = sweep
        t = time.perf_counter()
        seq = [train.train_step_jit(st, batch)[0] for st in seq]
        jax.block_until_ready(seq)
        ts["sequential"].append(time.perf_counter() - t)
    for k, v in ts.items():
        by[k] = dict(warmup_step_s=v[0], step_s=float(np.median(v[1:])))
    by["members"]["workers"] = train.sweep_workers(K)
    return hypers, by
