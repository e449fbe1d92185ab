"""Writing results so that a killed process never leaves a half-written file, and the one
JSON encoding every file of the project uses (``to_json``)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np


def _write_atomic(path, mode: str, write, *, fsync: bool = False) -> Path:
    """``write(f)`` into a temporary file beside ``path``, then rename it into place, so
    ``path`` is never half-written (a failure removes the temporary file); ``fsync`` puts the
    bytes on disk before the rename. Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            write(f)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it private; results are meant to be read
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place."""
    _write_atomic(path, "w", lambda f: f.write(text))


def to_json(x):
    """JSON-ready nested lists, dicts and numbers: numpy scalars and arrays become Python
    numbers and lists, dataclasses dicts of their fields (a field that is None left out), and
    non-finite numbers null (JSON has no inf or nan; where a field counts iterations, null
    means "not within the budget"; docs/formats.md)."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: to_json(getattr(x, f.name)) for f in dataclasses.fields(x)
                if getattr(x, f.name) is not None}
    if isinstance(x, dict):
        return {str(k): to_json(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [to_json(v) for v in x]
    if hasattr(x, "tolist") and hasattr(x, "dtype"):  # numpy (and jax) arrays and scalars
        return to_json(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json_atomic(path, obj) -> None:
    """Write ``to_json(obj)`` atomically, as ``write_text_atomic``."""
    write_text_atomic(path, json.dumps(to_json(obj), indent=2, allow_nan=False) + "\n")


def sha256(path) -> str:
    """The sha256 hex digest of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_npz_atomic(path, arrays: dict) -> str:
    """Write to a temporary name, fsync, rename; return the sha256 of the bytes written."""
    return sha256(_write_atomic(path, "wb", lambda f: np.savez(f, **arrays), fsync=True))
