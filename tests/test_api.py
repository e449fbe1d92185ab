"""The public API: ``import rgm_jax`` exports what a notebook needs, and loads no JAX until a
name is used (so the command line can choose its XLA devices first)."""

import subprocess
import sys

import pytest

import rgm_jax


def test_every_exported_name_resolves_to_what_its_module_defines():
    import importlib

    assert rgm_jax.__all__ == sorted(rgm_jax.__all__) and len(rgm_jax.__all__) > 30
    for name in rgm_jax.__all__:
        module, attr = rgm_jax._EXPORTS[name]
        assert getattr(rgm_jax, name) is getattr(importlib.import_module(module), attr), name
    assert set(rgm_jax.__all__) <= set(dir(rgm_jax))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        rgm_jax.nope  # noqa: B018


def test_import_loads_no_jax():
    code = "import sys, rgm_jax; assert 'jax' not in sys.modules, 'jax loaded'; rgm_jax.Hyper"
    out = subprocess.run([sys.executable, "-c", code + "; assert 'jax' in sys.modules"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
