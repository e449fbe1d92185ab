"""Small numeric helpers of the planner benchmark: medians, cost checkpoints, memory, cores."""

from __future__ import annotations

import math
import os
import resource

import jax
import numpy as np


def maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def device_memory() -> dict | None:
    try:
        st = jax.devices()[0].memory_stats()
    except Exception:
        return None
    if not st:
        return None
    keep = ("peak_bytes_in_use", "bytes_in_use", "bytes_limit")
    return {k: int(st[k]) for k in keep if k in st}


def med(x) -> float:
    x = np.asarray(x, np.float64)
    return float(np.median(x)) if x.size else math.nan


def ratio(cost, opt) -> np.ndarray:
    return np.asarray(cost, np.float64) / np.asarray(opt, np.float64)


def checkpoints(iterations: int, record_every: int) -> list[int]:
    """Iteration counts at which costs are compared: a quarter, half and all of the budget."""
    return sorted(
        {max(record_every, (iterations * f) // 4 // record_every * record_every) for f in (1, 2, 4)}
    )


def cost_at(curve, its: list[int], record_every: int) -> np.ndarray:
    """``curve[..., k]`` is the best cost after ``(k + 1) * record_every`` iterations."""
    curve = np.asarray(curve, np.float64)
    return np.stack([curve[..., i // record_every - 1] for i in its], axis=-1)


def summary_at(at_PxK: np.ndarray, opt_P: np.ndarray, its: list[int]) -> dict:
    """Median cost / optimum (failures count as inf) and problems solved, per checkpoint."""
    at = np.asarray(at_PxK, np.float64).reshape(len(opt_P), len(its))
    r = at / np.asarray(opt_P, np.float64)[:, None]
    return dict(
        cost_over_opt_at=dict(zip(map(str, its), np.median(r, axis=0), strict=True)),
        solved_at=dict(zip(map(str, its), np.isfinite(r).sum(axis=0), strict=True)),
        n=len(opt_P),
    )


def below_optimum(cost, opt) -> np.ndarray:
    """Which costs undercut the exact optimum by more than float noise (a bug if any)."""
    cost, opt = np.asarray(cost, np.float64), np.asarray(opt, np.float64)
    return cost < opt * (1 - 1e-6) - 1e-4


def cores_used() -> tuple[float, str]:
    """What the aggregate rate is divided by for ``speedup_vs_ompl``, and why."""
    n_dev = jax.local_device_count()
    if jax.default_backend() == "cpu":
        n = len(os.sched_getaffinity(0))
        return n, (
            f"all CPU cores available to the process (sched_getaffinity = {n}); plan_batch "
            f"shards the problems over the {n_dev} XLA CPU device(s), whose thread pools "
            "share those cores"
        )
    return 1.0, (
        f"one {jax.default_backend()} device ({jax.devices()[0].device_kind}): the "
        "rate is per accelerator, not per CPU core"
    )
