"""Sweeps: a stacked ``TrainState`` (one member per hyperparameter setting) stepped together.

``init_sweep`` stacks K members; ``sweep_step`` steps every member on one batch, as one vmapped
program on an accelerator and member by member, on threads, on a CPU (``sweep_strategy``).
"""

from __future__ import annotations

import functools
import os
import weakref
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp

from rgm_jax.train.config import Hyper, ModelConfig
from rgm_jax.train.step import (
    STEP_COMPILER_OPTIONS,
    TrainState,
    init_state,
    train_step,
    train_step_jit,
)


def init_sweep(key: jax.Array, config: ModelConfig, hypers: Hyper) -> TrainState:
    """A stacked state for a stacked ``hypers`` ([K] leaves): member k is exactly
    ``init_state(jax.random.split(key, K)[k], config, hypers[k])`` (K calls of the one
    compiled init, stacked: cheaper to compile than a vmapped init)."""
    hypers = hypers.as_arrays()
    K = jax.tree.leaves(hypers)[0].shape[0]
    keys = jax.random.split(key, K)
    members = [
        init_state(keys[k], config, jax.tree.map(lambda x, k=k: x[k], hypers)) for k in range(K)
    ]
    return jax.tree.map(lambda *x: jnp.stack(x), *members)


# A sweep's members stepped together, as one vmapped program.
sweep_step_vmap = jax.jit(jax.vmap(train_step, in_axes=(0, None)), donate_argnums=0,
                          compiler_options=STEP_COMPILER_OPTIONS)


@functools.partial(jax.jit, static_argnums=1)
def _unstack(state: TrainState, K: int) -> list[TrainState]:
    return [jax.tree.map(lambda x, k=k: x[k], state) for k in range(K)]


@jax.jit
def _stack(trees: list):
    return jax.tree.map(lambda *x: jnp.stack(x), *trees)


SWEEP_STRATEGIES = ("vmap", "members")


def sweep_strategy(backend: str | None = None) -> str:
    """The faster way to step a sweep on ``backend`` (default: JAX's default backend).

    On a CPU the vmapped program runs at a fraction of K separate steps, and one member after
    another inside one program (``lax.map``, or the members unrolled) is no faster than K
    separate steps, so ``"members"`` is K separate steps of ``train_step_jit``'s program, run
    side by side on threads (experiments/results/model_bench.md). On an accelerator one small
    model leaves the chip idle, which is what the vmap is for."""
    return "members" if (backend or jax.default_backend()) == "cpu" else "vmap"


def sweep_workers(K: int) -> int:
    """How many members the ``"members"`` strategy steps at once: one a core, at most K. Each
    step in flight holds its own temporary buffers, and more threads than cores measured no
    faster on ``small`` (docs/model.md, "Sweeps")."""
    return max(1, min(K, len(os.sched_getaffinity(0))))


def _threads_trace_as_the_caller() -> bool:
    """Whether a fresh thread would trace ``train_step_jit`` as this one does. JAX keeps
    context managers' settings (``jax.enable_x64``, ``jax.default_device``, ...) per thread,
    so under one a worker thread would trace another program (without ``enable_x64``, one that
    fails on float64 inputs): the members then run in the caller's thread. The comparison
    reads JAX's trace context, the key of its compilation cache (a private module, so: no
    threads where it is missing)."""
    try:
        from jax._src.config import trace_context
    except ImportError:
        return False
    with ThreadPoolExecutor(1) as pool:
        return pool.submit(trace_context).result() == trace_context()


def sweep_step(state: TrainState, batch: dict, strategy: str | None = None,
               workers: int | None = None) -> tuple[TrainState, dict]:
    """One ``train_step`` for every member of a stacked sweep state (``init_sweep``) on the
    same batch; metrics with a leading ``[K]`` axis. The state is consumed (its buffers are
    reused; do not read it afterwards). ``strategy``: ``"vmap"`` (one vmapped program) or
    ``"members"`` (the members taken apart, ``train_step_jit`` on each, ``workers`` of them
    at a time on threads, stacked again); None picks ``sweep_strategy()``. ``workers``
    (``"members"`` only; default ``sweep_workers(K)``): 1 steps them one after another in this
    thread, as it does whenever a thread-local JAX setting is in force here. Every way gives
    every member's ``train_step``; the member strategy runs the very program a single step
    runs, so its members are that step's bit for bit (tested)."""
    strategy = strategy or sweep_strategy()
    if strategy not in SWEEP_STRATEGIES:
        raise ValueError(f"sweep_step: strategy={strategy!r}; expected one of "
                         f"{SWEEP_STRATEGIES} or None")
    if workers is not None and (strategy != "members" or int(workers) < 1):
        raise ValueError(f"sweep_step: workers={workers!r}; it is a count of 1 or more, and "
                         f'only the "members" strategy takes one (strategy={strategy!r})')
    if strategy == "vmap":
        return sweep_step_vmap(state, batch)
    K = int(jax.tree.leaves(state.g_params)[0].shape[0])
    members = _take_members(state, K)
    n = sweep_workers(K) if workers is None else min(int(workers), K)
    if n == 1 or not _threads_trace_as_the_caller():
        out = [train_step_jit(one, batch) for one in members]
    else:
        def step(one):  # waits for its member, so each thread runs one step at a time
            return jax.block_until_ready(train_step_jit(one, batch))

        with ThreadPoolExecutor(n) as pool:
            out = list(pool.map(step, members))
    new, metrics = _stack(out)
    _keep_members(new, [st for st, _ in out])
    return new, metrics


# The members each stacked state that ``sweep_step`` returned was stacked from, while that
# state lives: the next step takes them instead of copying them out again (K x leaves copies,
# each an XLA:CPU thunk of its own), so a sweep holds its state twice. Keyed by id, checked by
# a weak reference; an entry is taken once, since the step donates the members' buffers.
_MEMBERS: dict[int, tuple[weakref.ref, list]] = {}


def _keep_members(stacked: TrainState, members: list) -> None:
    key = id(stacked)
    _MEMBERS[key] = (weakref.ref(stacked), members)
    weakref.finalize(stacked, _MEMBERS.pop, key, None)


def _take_members(stacked: TrainState, K: int) -> list:
    ref, members = _MEMBERS.pop(id(stacked), (None, None))
    if ref is not None and ref() is stacked and len(members) == K:
        return members
    return _unstack(stacked, K)

