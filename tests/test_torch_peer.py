"""experiments/model_bench/torch_peer.py, the PyTorch peer of the train step (the ``bench-torch``
extra): the same parameter counts as the Flax networks per preset, and a step that trains. JAX's
side is shapes only (``jax.eval_shape``): nothing here compiles the JAX train step."""

import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from rgm_jax import train  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _script(name):
    """experiments/model_bench/<name>.py as a module (a script, not part of the package)."""
    path = ROOT / "experiments" / "model_bench" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


tp = _script("torch_peer")


@pytest.fixture
def one_thread():
    """One intra-op thread: beside pytest-xdist's other worker, more threads wait on each other
    at every op's barrier."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.mark.parametrize("preset", sorted(train.PRESETS))
def test_param_counts_equal_jax(preset):
    cfg = train.PRESETS[preset]
    jax_n = tp.jax_param_counts(cfg)
    assert set(jax_n) == {"g", "d1", "d2"} and min(jax_n.values()) > 0
    assert tp.param_counts(cfg) == jax_n


def test_tiny_step_trains(one_thread):
    cfg = train.PRESETS["tiny"]
    step = tp.make_step(cfg, train.Hyper(pixel_weight=1.0), B=2)
    before = [{k: v.detach().clone() for k, v in n.state_dict().items()} for n in step.nets]
    out = step()
    assert {"g_loss", "d1_loss", "d2_loss", "g_adv", "pixel"} <= out.keys()
    assert all(np.isfinite(float(v)) for v in out.values()), out
    for net, old in zip(step.nets, before, strict=True):
        new = net.state_dict()
        params = {k for k, _ in net.named_parameters()}
        # every network's weights moved, and its BatchNorm running averages too
        assert any(not torch.equal(new[k], old[k]) for k in params)
        assert any(not torch.equal(new[k], old[k]) for k in new if "running" in k)
        assert all(v.abs().max() <= 1.0 for k, v in new.items()
                   if k in params and net is not step.nets[0])  # D clipped to Hyper.clip


def test_time_step_reports_threads(one_thread):
    ts = tp.time_step(train.PRESETS["tiny"], train.Hyper(), B=2, steps=2, warmup=0, threads=1)
    assert len(ts) == 2 and all(t > 0 for t in ts) and ts.threads == 1


def test_package_never_imports_torch():
    pat = re.compile(r"^\s*(import|from)\s+torch\b", re.M)
    hits = [p for p in (ROOT / "rgm_jax").rglob("*.py") if pat.search(p.read_text())]
    assert not hits
