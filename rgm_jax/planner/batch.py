"""The planner's front door: checks its inputs on the host, then one compiled, vmapped call."""

from __future__ import annotations

import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from rgm_jax.planner import rrt
from rgm_jax.planner.config import PlannerConfig
from rgm_jax.planner.rrt import PlanResult


def _core(occ_BxHxW, start_Bx2, goal_Bx2, heur_BxHxW, keys, opt_B, cfg: PlannerConfig):
    B, H, W = occ_BxHxW.shape
    if heur_BxHxW is not None:
        heur_BxHxW = jnp.maximum(
            jax.image.resize(heur_BxHxW.astype(jnp.float32), (B, H, W), "linear"), 0.0
        )
    seeded = keys.ndim == 2
    S = keys.shape[0] if seeded else 1
    # Every (seed, problem) run is one row; rows go through in chunks of cfg.chunk, vmapped
    # within a chunk and one chunk after another, so the working set stays in cache.
    b_R = jnp.tile(jnp.arange(B), S)
    k_R = keys.reshape(-1)

    def prob(b):
        h = None if heur_BxHxW is None else heur_BxHxW[b]
        return rrt.problem(occ_BxHxW[b], start_Bx2[b], goal_Bx2[b], h, opt_B[b], cfg)

    chunk = cfg.chunk or (8 if jax.default_backend() == "cpu" else S * B)
    if cfg.stops_early and cfg.refill and chunk < S * B:
        res = _refilled(prob, b_R, k_R, chunk, cfg)
    else:
        res = jax.lax.map(lambda a: rrt.plan_problem(prob(a[0]), a[1], cfg), (b_R, k_R),
                          batch_size=min(chunk, S * B))
    if seeded:
        res = jax.tree.map(lambda x: x.reshape((S, B) + x.shape[1:]), res)
    return res


def _refilled(prob, b_R, k_R, C: int, cfg: PlannerConfig) -> PlanResult:
    """Every row's run, ``C`` at a time, each slot taking the next row as soon as its run is
    over: runs that stop early vary in length many times over, and a fixed
    chunk would run until its slowest run ends. A row's result depends on its own inputs
    only, so it is the result ``lax.map`` over chunks gives. ``prob(b)`` builds problem b's
    ``rrt.Problem``."""
    R = b_R.shape[0]

    def fresh(row):
        p = prob(b_R[row])
        return p, rrt.start_run(p, cfg)

    probs, runs = jax.vmap(fresh)(jnp.arange(C))
    p0, r0 = jax.tree.map(lambda a: a[0], (probs, runs))
    out = jax.tree.map(lambda a: jnp.zeros((R,) + a.shape, a.dtype),
                       jax.eval_shape(lambda r, p: rrt.finish(r, p, cfg), r0, p0))

    def body(c):
        probs, runs, row_C, nxt, out = c
        keys = k_R[jnp.maximum(row_C, 0)]
        runs = jax.vmap(lambda r, p, k: rrt.record(r, p, k, cfg))(runs, probs, keys)
        over = (row_C >= 0) & jax.vmap(lambda r: rrt.run_over(r, cfg))(runs)
        slots = jnp.nonzero(over, size=C, fill_value=0)[0]

        def one(i, c):  # a slot whose run is over: keep its result, start the next row
            probs, runs, row_C, nxt, out = c
            k = slots[i]
            p, r = jax.tree.map(lambda a: a[k], (probs, runs))
            out = jax.tree.map(lambda o, v: o.at[row_C[k]].set(v), out, rrt.finish(r, p, cfg))
            new = jnp.minimum(nxt, R - 1)
            p_new, r_new = fresh(new)
            take = nxt < R
            probs, runs = jax.tree.map(
                lambda a, v, old: a.at[k].set(jnp.where(take, v, old)),
                (probs, runs), (p_new, r_new), (p, r))
            row_C = row_C.at[k].set(jnp.where(take, nxt, -1))
            return probs, runs, row_C, nxt + take.astype(nxt.dtype), out

        return jax.lax.fori_loop(0, jnp.sum(over.astype(jnp.int32)), one,
                                 (probs, runs, row_C, nxt, out))

    c0 = (probs, runs, jnp.arange(C), jnp.array(C), out)
    return jax.lax.while_loop(lambda c: jnp.any(c[2] >= 0), body, c0)[4]


plan_batch_jit = jax.jit(_core, static_argnames=("cfg",))
DEFAULT = PlannerConfig()


@functools.lru_cache(maxsize=32)
def _sharded_core(cfg: PlannerConfig, n_dev: int, seeded: bool, has_heur: bool):
    """``_core`` with the problem axis split over the first ``n_dev`` devices (shard_map).

    Problems are independent, so each device plans its share with no communication. On a CPU
    this needs ``--xla_force_host_platform_device_count``: one XLA device does not keep every
    core busy (experiments/results/bench.md has the measured gain).
    """
    from jax.sharding import Mesh
    from jax.sharding import PartitionSpec as P

    mesh = Mesh(np.array(jax.devices()[:n_dev]), ("p",))
    pb = P("p")
    kspec = P(None, "p") if seeded else pb
    in_specs = (pb, pb, pb, pb if has_heur else None, kspec, pb)

    def f(occ, s, g, h, k, o):
        return _core(occ, s, g, h, k, o, cfg)

    # check_vma=False: the loop carries begin replicated and become per-device; nothing here
    # communicates, so the varying-axis check has nothing to protect.
    return jax.jit(jax.shard_map(f, mesh=mesh, in_specs=in_specs, out_specs=kspec,
                                 check_vma=False))


def run(occ, start, goal, heur, keys, opt, cfg: PlannerConfig, devices: int | None = None):
    """The front door's core past its host checks, for callers whose inputs are valid by
    construction (the dataset build): jnp arrays as ``plan_batch`` makes them (bool maps,
    float32 points in free cells, typed keys ``[B]`` or ``[S, B]``, float32 optima), the
    problems sharded over ``devices`` (default: all)."""
    n_dev = len(jax.devices()) if devices is None else devices
    if not 1 <= n_dev <= len(jax.devices()):
        raise ValueError(f"devices={devices}: must be between 1 and the {len(jax.devices())} "
                         "available")
    B = occ.shape[0]
    if n_dev == 1 or B == 1:
        return plan_batch_jit(occ, start, goal, heur, keys, opt, cfg=cfg)
    pad = (-B) % n_dev  # pad with copies of problem 0, dropped again below

    def padded(x, axis=0):
        if x is None or pad == 0:
            return x
        idx = jnp.concatenate([jnp.arange(B), jnp.zeros(pad, jnp.int32)])
        return jnp.take(x, idx, axis=axis)

    seeded = keys.ndim == 2
    fn = _sharded_core(cfg, n_dev, seeded, heur is not None)
    res = fn(padded(occ), padded(start), padded(goal), padded(heur),
             padded(keys, 1 if seeded else 0), padded(opt))
    if pad:
        res = jax.tree.map(lambda x: x[:, :B] if seeded else x[:B], res)
    return res


def _points(name: str, p, B: int, occ: np.ndarray) -> np.ndarray:
    p = np.asarray(p)
    if p.shape != (B, 2):
        raise ValueError(f"{name} must have shape ({B}, 2) as (x, y) per problem, got {p.shape}")
    if not np.issubdtype(p.dtype, np.number) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must hold finite numbers")
    _, H, W = occ.shape
    off = (p[:, 0] < 0) | (p[:, 0] >= W) | (p[:, 1] < 0) | (p[:, 1] >= H)
    if off.any():
        b = int(np.argmax(off))
        raise ValueError(f"{name}[{b}] = {p[b].tolist()} lies outside the {W} x {H} map")
    c = p[:, 0].astype(np.int64)
    r = p[:, 1].astype(np.int64)
    blocked = occ[np.arange(B), r, c]
    if blocked.any():
        b = int(np.argmax(blocked))
        raise ValueError(f"{name}[{b}] = {p[b].tolist()} lies in an obstacle cell (row {r[b]}, "
                         f"column {c[b]})")
    return p.astype(np.float32)


def _keys(keys, seed: int, B: int):
    if keys is None:
        return jax.random.split(jax.random.key(seed), B)
    keys = jnp.asarray(keys)
    if not jnp.issubdtype(keys.dtype, jax.dtypes.prng_key):
        raise ValueError("keys must be typed PRNG keys from jax.random.key / jax.random.split, "
                         f"got dtype {keys.dtype}")
    if keys.ndim == 0:
        return jax.random.split(keys, B)
    if keys.shape[-1] != B or keys.ndim > 2:
        raise ValueError(f"keys must have shape (), ({B},) or (S, {B}), got {keys.shape}")
    return keys


def plan_batch(
    occ_BxHxW,
    start_Bx2,
    goal_Bx2,
    heuristic_BxHxW=None,
    keys=None,
    config: PlannerConfig = DEFAULT,
    *,
    opt_cost_B=None,
    seed: int = 0,
    devices: int | None = None,
) -> PlanResult:
    """Plan B problems at once (and S seeds of each when ``keys`` is ``[S, B]``).

    occ_BxHxW: bool, True = obstacle. start_Bx2, goal_Bx2: (x, y) in cells, in free cells.
    heuristic_BxHxW: float >= 0 at any resolution (resized to H x W), needed by the ``hrrt_*``
    algorithms; an all-zero heuristic falls back to uniform sampling with a warning.
    keys: a key, ``[B]`` keys, or ``[S, B]`` keys (None: from ``seed``).
    opt_cost_B: exact optimal costs, when known, for ``hit_iter``.
    devices: how many of ``jax.devices()`` share the problems (default: all of them).
    Returns a ``PlanResult`` whose leaves lead with ``[B]`` or ``[S, B]``.
    """
    occ = np.asarray(occ_BxHxW)
    if occ.ndim != 3:
        raise ValueError(f"occ_BxHxW must be 3-D [B, H, W], got shape {occ.shape}")
    if occ.dtype != np.bool_:
        raise ValueError(f"occ_BxHxW must be bool (True = obstacle), got dtype {occ.dtype}")
    B, H, W = occ.shape
    if B == 0 or H == 0 or W == 0:
        raise ValueError(f"occ_BxHxW must be non-empty, got shape {occ.shape}")
    start = _points("start_Bx2", start_Bx2, B, occ)
    goal = _points("goal_Bx2", goal_Bx2, B, occ)
    heur = None
    if config.uses_heuristic:
        if heuristic_BxHxW is None:
            raise ValueError(f"algorithm {config.algorithm!r} samples from a heuristic: pass "
                             "heuristic_BxHxW")
        heur = np.asarray(heuristic_BxHxW)
        if heur.ndim != 3 or heur.shape[0] != B or 0 in heur.shape:
            raise ValueError(f"heuristic_BxHxW must have shape ({B}, h, w), got {heur.shape}")
        if not np.issubdtype(heur.dtype, np.number) and heur.dtype != np.bool_:
            raise ValueError(f"heuristic_BxHxW must be numeric, got dtype {heur.dtype}")
        heur = heur.astype(np.float32)
        if not np.all(np.isfinite(heur)) or (heur < 0).any():
            raise ValueError("heuristic_BxHxW must be finite and >= 0")
        empty = heur.reshape(B, -1).max(axis=1) <= 0
        if empty.any():
            warnings.warn(f"heuristic_BxHxW is all zero for problems {np.flatnonzero(empty)[:8]}"
                          f"{'...' if empty.sum() > 8 else ''}: they sample uniformly",
                          stacklevel=2)
    elif heuristic_BxHxW is not None:
        warnings.warn(f"algorithm {config.algorithm!r} ignores heuristic_BxHxW", stacklevel=2)
    if opt_cost_B is None:
        opt = np.full((B,), np.inf, np.float32)
    else:
        opt = np.asarray(opt_cost_B, np.float32)
        if opt.shape != (B,):
            raise ValueError(f"opt_cost_B must have shape ({B},), got {opt.shape}")
    return run(jnp.asarray(occ), jnp.asarray(start), jnp.asarray(goal),
                None if heur is None else jnp.asarray(heur), _keys(keys, seed, B),
                jnp.asarray(opt), config, devices)


def plan(occ_HxW, start_2, goal_2, heuristic_HxW=None, key=None,
         config: PlannerConfig = DEFAULT, *, opt_cost=None, seed: int = 0) -> PlanResult:
    """One problem: ``plan_batch`` with B = 1, batch axis removed."""
    occ = np.asarray(occ_HxW)
    if occ.ndim != 2:
        raise ValueError(f"occ_HxW must be 2-D [H, W], got shape {occ.shape}")
    res = plan_batch(
        occ[None], np.asarray(start_2, np.float64)[None], np.asarray(goal_2, np.float64)[None],
        None if heuristic_HxW is None else np.asarray(heuristic_HxW)[None],
        None if key is None else jnp.asarray(key)[None], config,
        opt_cost_B=None if opt_cost is None else np.asarray([opt_cost]), seed=seed,
    )
    return jax.tree.map(lambda x: x[0], res)
