"""Faults that really happen: a training process killed with SIGKILL at a random step, then
resumed, ends with the parameters of a run that was never killed."""

import os
import subprocess
import sys

import numpy as np
import pytest

from rgm_jax.train import checkpoint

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


def _kill_and_resume(ctx):
    """The uninterrupted run, then the one killed with SIGKILL at a step drawn from a fixed
    seed (a failure names it and the same command reproduces it), then its resume; each to
    its end. Returns ``(folder, kill_after, killed_at)``. A background job (tests/conftest.py):
    it overlaps the tests before this one. The runs go one after another, so the later two
    load the compiled programs of the first (the session's compilation cache)."""
    (ctx.tmp / "data").mkdir()
    data = ctx.fake_dataset(ctx.tmp / "data")
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    ref = ctx.popen(_train_cmd(data, ctx.tmp / "ref"), env=env, stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE, text=True)
    err = ref.communicate(timeout=600)[1]
    assert ref.returncode == 0, err[-2000:]
    kill_after = int(np.random.default_rng(KILL_SEED).integers(3, STEPS - 8))
    run = ctx.tmp / "killed"
    why = ctx.kill_when(_train_cmd(data, run), run / "metrics.jsonl", '"kind": "train"',
                        kill_after, env=env)
    assert not why, f"the kill after {kill_after} train lines: {why}"
    killed_at = _train_lines(run)
    assert killed_at < STEPS, (kill_after, killed_at)
    resumed = ctx.popen(_train_cmd(data, run, "--resume"), env=env, stdout=subprocess.DEVNULL,
                        stderr=subprocess.PIPE, text=True)
    err = resumed.communicate(timeout=600)[1]
    assert resumed.returncode == 0, err[-2000:]
    return ctx.tmp, kill_after, killed_at


@pytest.mark.slow  # subprocesses, one killed and resumed
@pytest.mark.background.with_args(_kill_and_resume)
def test_sigkill_at_a_random_step_then_resume_equals_the_uninterrupted_run(background,
                                                                            run_files):
    root, kill_after, killed_at = background.result(_kill_and_resume)
    run = root / "killed"
    a, _ = checkpoint.load(root / "ref")
    b, _ = checkpoint.load(run)
    assert int(a.step) == int(b.step) == STEPS
    assert all(np.array_equal(x, y) for x, y in zip(run_files.leaves(a), run_files.leaves(b),
                                                    strict=True)), \
        f"killed after {killed_at} steps (drawn: {kill_after}, seed {KILL_SEED})"
    for kind in ("train", "eval"):  # the log is the uninterrupted run's, line for line
        assert run_files.lines(run / "metrics.jsonl", kind) == run_files.lines(
            root / "ref" / "metrics.jsonl", kind), f"killed after {killed_at} steps"


def test_a_torn_last_metrics_line_is_dropped_on_resume(tmp_path):
    from rgm_jax.train.loop import _truncate_metrics

    f = tmp_path / "metrics.jsonl"
    f.write_text('{"step": 1, "kind": "train"}\n{"step": 2, "kind": "train"}\n{"step": 3, "ki')
    _truncate_metrics(f, 2)
    assert f.read_text() == '{"step": 1, "kind": "train"}\n{"step": 2, "kind": "train"}\n'
