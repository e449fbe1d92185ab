"""Where a result was measured: one description of the machine for every script that records
it (``describe``), and the line a table prints from it (``one_line``)."""

from __future__ import annotations

import datetime
import os
import platform
import sys
from pathlib import Path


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


def ompl_version() -> str | None:
    """The installed ``ompl`` distribution's version, or None."""
    try:
        from importlib.metadata import version

        return version("ompl")
    except Exception:
        return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def describe() -> dict:
    """The CPU, the cores this process may use, the accelerator JAX sees, library versions, the
    load average (other work on a shared machine skews timings) and the UTC date. Imports JAX:
    call it after a script has chosen its XLA devices."""
    import jax
    import numpy as np

    dev = jax.devices()
    try:
        ov = ompl_version()
    except Exception:  # OMPL is optional; any failure to load it means "not here"
        ov = None
    return dict(
        platform=platform.platform(),
        python=platform.python_version(),
        cpu_model=_cpu_model(),
        cpu_count=os.cpu_count(),
        cpu_affinity=len(os.sched_getaffinity(0)),
        jax_version=jax.__version__,
        numpy_version=np.__version__,
        ompl_version=ov,
        backend=jax.default_backend(),
        device_kind=dev[0].device_kind,
        device_count=len(dev),
        devices=[str(d) for d in dev],
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        load_avg_1_5_15=list(os.getloadavg()),
        date_utc=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    )


def one_line(m: dict | None = None) -> str:
    """"<cpu>, <n> cores, <backend> (<device kind> x <count>), jax <version>" of ``describe()``
    (or of a description read back from a file; a missing field reads "?")."""
    m = describe() if m is None else m
    g = lambda k: m.get(k, "?")  # noqa: E731
    return (f"{g('cpu_model')}, {g('cpu_affinity')} cores, {g('backend')} ({g('device_kind')} "
            f"x {g('device_count')}), jax {g('jax_version')}")
