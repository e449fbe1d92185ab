"""A slow path that only the problems needing it pay for, under ``vmap``.

``lax.cond`` with a batched predicate becomes a ``select``: every problem vmapped together runs
both branches. The planner's exact fallbacks (a nearest node outside the query's buckets, an
overflowing bucket, a truncated near set, a crowded goal) are needed by few problems at a
time, so ``rowwise`` gives them a batching rule of their own: the fast answer for every row,
then the slow function once for each row that needs it, in a loop over those rows only.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp


def rowwise(slow: Callable) -> Callable:
    """``f(need, fast, *args) = slow(fast, *args) if need else fast``, with a batching rule that
    runs ``slow`` for the rows that need it only, one row at a time (so ``slow`` may branch with
    ``lax.cond`` for real). ``slow`` returns a pytree shaped like ``fast``."""

    @jax.custom_batching.custom_vmap
    def f(need, fast, *args):
        return jax.lax.cond(need, lambda: slow(fast, *args), lambda: fast)

    @f.def_vmap
    def rule(axis_size, in_batched, need, fast, *args):
        B = axis_size

        def batched(x, b):
            return x if b else jnp.broadcast_to(x, (B,) + jnp.shape(x))

        need, fast, args = jax.tree.map(
            batched, (need, fast, args), (in_batched[0], in_batched[1], tuple(in_batched[2:])))
        if B == 1:  # a real branch, without the loop's row copies
            def one():  # rows taken inside the branch: its operands are the loop's own buffers
                row = jax.tree.map(lambda a: a[0], (fast, *args))
                return jax.tree.map(lambda a: a[None], slow(*row))

            out = jax.lax.cond(need[0], one, lambda: fast)
            return out, jax.tree.map(lambda _: True, out)
        rows = jnp.nonzero(need, size=B, fill_value=0)[0]

        def one(k, out):
            r = rows[k]
            res = slow(*jax.tree.map(lambda a: a[r], (out, *args)))
            return jax.tree.map(lambda o, v: o.at[r].set(v), out, res)

        out = jax.lax.fori_loop(0, jnp.sum(need.astype(jnp.int32)), one, fast)
        return out, jax.tree.map(lambda _: True, out)

    return f

