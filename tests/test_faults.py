"""Faults that really happen: a training process killed with SIGKILL at a random step, then
resumed, ends with the parameters of a run that was never killed."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from rgm_jax import checkpoint

STEPS = 40
KILL_SEED = 20261215


def _train_cmd(data, out, *extra):
    # tiny preset, checkpoints every 5 steps, evaluation and figures only at the end
    return [sys.executable, "-m", "rgm_jax.cli", "train", "--preset", "tiny", "--data",
            str(data), "--out", str(out), "--steps", str(STEPS), "--save-every", "5",
            "--set", f"eval_every={STEPS}", "--set", f"figure_every={STEPS}",
            "--set", "pixel_weight=1.0", "--no-progress", *extra]


def _train_lines(run) -> int:
    f = run / "metrics.jsonl"
    if not f.exists():
        return 0
    return sum('"kind": "train"' in ln for ln in f.read_text().splitlines())


@pytest.mark.slow  # a subprocess that is killed and resumed
def test_sigkill_at_a_random_step_then_resume_equals_the_uninterrupted_run(tmp_path, run_files,
                                                                            fake_dataset):
    (tmp_path / "data").mkdir()
    data = fake_dataset(tmp_path / "data")
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    ref = subprocess.Popen(_train_cmd(data, tmp_path / "ref"), env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # a step drawn from a fixed seed: a failure names it and the same command reproduces it
    kill_after = int(np.random.default_rng(KILL_SEED).integers(3, STEPS - 8))
    run = tmp_path / "killed"
    victim = subprocess.Popen(_train_cmd(data, run), env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while _train_lines(run) < kill_after and victim.poll() is None:
        assert time.monotonic() - t0 < 300, "the run never got going"
        time.sleep(0.005)
    victim.send_signal(signal.SIGKILL)
    assert victim.wait() == -signal.SIGKILL, f"the run ended before the kill at {kill_after}"
    killed_at = _train_lines(run)
    assert killed_at < STEPS, (kill_after, killed_at)
    resumed = subprocess.run(_train_cmd(data, run, "--resume"), env=env, capture_output=True,
                             text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert ref.wait(timeout=600) == 0, ref.stderr.read()[-2000:]

    a, _ = checkpoint.load(tmp_path / "ref")
    b, _ = checkpoint.load(run)
    assert int(a.step) == int(b.step) == STEPS
    assert all(np.array_equal(x, y) for x, y in zip(run_files.leaves(a), run_files.leaves(b),
                                                    strict=True)), \
        f"killed after {killed_at} steps (drawn: {kill_after}, seed {KILL_SEED})"
    for kind in ("train", "eval"):  # the log is the uninterrupted run's, line for line
        assert run_files.lines(run / "metrics.jsonl", kind) == run_files.lines(
            tmp_path / "ref" / "metrics.jsonl", kind), f"killed after {killed_at} steps"


def test_a_torn_last_metrics_line_is_dropped_on_resume(tmp_path):
    from rgm_jax.train_loop import _truncate_metrics

    f = tmp_path / "metrics.jsonl"
    f.write_text('{"step": 1, "kind": "train"}\n{"step": 2, "kind": "train"}\n{"step": 3, "ki')
    _truncate_metrics(f, 2)
    assert f.read_text() == '{"step": 1, "kind": "train"}\n{"step": 2, "kind": "train"}\n'
