"""Wall time of a call with JAX's compilation left out.

The first call of a jitted function at new shapes traces, lowers and compiles it; an
evaluation calls the planner and the model once per problem set, so timing those calls as
they are would charge each set its compilation. JAX reports the durations of those stages to
``jax.monitoring`` listeners; ``timed`` subtracts what was reported during its call, so a first
call times like a later one.
"""

from __future__ import annotations

import threading
import time

import jax

_COMPILE_EVENTS = frozenset({
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
})
_lock = threading.Lock()
_compile_s = 0.0


def _listener(event: str, seconds: float, **_) -> None:
    global _compile_s
    if event in _COMPILE_EVENTS:
        with _lock:
            _compile_s += seconds


jax.monitoring.register_event_duration_secs_listener(_listener)


def compile_seconds() -> float:
    """Seconds JAX has spent compiling in this process since this module was imported."""
    return _compile_s


def timed(fn, *args, **kwargs):
    """``(fn(*args, **kwargs), run_s, compile_s)``: the result with its arrays ready, the
    call's wall seconds less the compilation JAX reported during it, and that compilation."""
    c0 = _compile_s
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args, **kwargs))
    wall = time.perf_counter() - t0
    comp = _compile_s - c0
    return out, max(wall - comp, 0.0), comp
