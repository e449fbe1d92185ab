"""Devices: how this process sees the machine. (Meshes for training come with that issue.)"""

from __future__ import annotations

import os
import sys


def split_cpu_into_devices(n: int | None = None) -> bool:
    """Ask XLA for one CPU device per core (``n`` default: the cores this process may use).

    A single XLA:CPU device runs the planner's small whole-buffer ops on about one core;
    sharding the problem axis over one device per core uses them all. Must run before jax is
    imported; returns False (and changes nothing) when jax already is, or when XLA_FLAGS
    already sets a device count.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "jax" in sys.modules or "xla_force_host_platform_device_count" in flags:
        return False
    n = n or len(os.sched_getaffinity(0))
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
    return True
