"""Shared fixtures: a stand-in for the tiny dataset, a tiny trained run, and readers of a run's
files. Session-scoped, so the compiled train step and the run are made once for the suite.

Tests run with ``jax_numpy_rank_promotion="raise"``: an implicit broadcast between arrays of
different ranks is an error here, so a shape bug cannot hide behind broadcasting.

The subprocesses the tests start share one persistent XLA compilation cache, a fresh directory
for the session, removed at its end: a program that one of them compiled, the next one (a
resumed run, a rerun build) loads instead of compiling it again. A hit loads the very
executable a compilation would make, so no test sees other code. This process reads the cache
too (the demo and the notebooks compile a few of its tests' programs, often first: the
planner's, the tiny step, the generator) but writes nothing to it: when it wrote its long
compiles, no child loaded any of them (docs/status.md), so writes would cost time and save
none. JAX writes an entry in place, unlocked: a read that met a write of the same program in
progress would fail to decompress it, warn and compile instead. (A ``JAX_COMPILATION_CACHE_DIR``
set beforehand is used instead, by this process too, with JAX's own settings, and kept.)

Tests whose work is other processes run that work in the background from the start of the
session (``Background`` below), on the core the in-process tests leave idle.
"""

import atexit
import gc
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import types
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import numpy as np
import pytest

from rgm_jax import data, io_utils, train
from rgm_jax.data.dataset import write_manifest
from rgm_jax.train import loop as train_loop

jax.config.update("jax_numpy_rank_promotion", "raise")

if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):  # read by JAX at import: children
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="rgm-jax-xla-cache-")
    atexit.register(shutil.rmtree, os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)
    # read only: no compile is long enough to be written
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float("inf"))

TINY_MODEL = train.PRESETS["tiny"]
TINY_RUN = train_loop.RunConfig(steps=6, batch_size=4, save_every=3, eval_every=3,
                                figure_every=6, eval_problems=4, disk_radius=1.5)
TINY_HYPER = train.Hyper(pixel_weight=1.0)


def write_fake_dataset(root, cfg=data.PRESETS["tiny"], P=12):
    """A dataset in the builder's format without planning: random maps, a straight band from
    start to goal as the ground truth (the training loop must not care where labels came
    from). Train and test splits of bugtrap, ``P`` problems each."""
    S = TINY_MODEL.size
    rng = np.random.default_rng(0)
    shards = []
    for split, fam in (("train", "bugtrap"), ("test", "bugtrap")):
        occ = rng.random((P, S, S)) > 0.85
        start = rng.uniform(2, S - 2, (P, 2)).astype(np.float32)
        goal = rng.uniform(2, S - 2, (P, 2)).astype(np.float32)
        for p in (start, goal):  # starts and goals in free cells, as the builder's are
            occ[np.arange(P), p[:, 1].astype(int), p[:, 0].astype(int)] = False
        t = np.linspace(0, 1, 64)[None, :, None]
        pts = np.clip((start[:, None] + t * (goal - start)[:, None]).astype(int), 0, S - 1)
        heur = np.zeros((P, S, S), np.uint8)
        for p in range(P):
            heur[p, pts[p, :, 1], pts[p, :, 0]] = 255
        heur[occ] = 0
        arrays = dict(maps=occ, maps_model=occ, map_index=np.arange(P, dtype=np.int32),
                      start=start, goal=goal, heuristic=heur, quality=np.ones(P, np.float32))
        f = f"{split}-{fam}-0000.npz"
        shards.append(data.Shard(f, split, fam, (0, P), io_utils.write_npz_atomic(root / f, arrays),
                                 dict(problems=P, kept=P, dropped=0, dropped_quality=[])))
    write_manifest(root, cfg, shards, shards, complete=True)
    return root


# Runs a command and kills it with SIGKILL once ``path`` exists and holds ``count`` lines that
# contain ``needle``: a process of its own, so that no pause of the test process (a long call
# that holds the GIL) can let the command run past the point. Exits 0 once it has killed it.
KILL_WHEN = """
import signal, subprocess, sys, time
path, needle, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
p = subprocess.Popen(sys.argv[4:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

def reached():
    try:
        with open(path) as f:
            return sum(needle in line for line in f) >= count
    except FileNotFoundError:
        return False

t0 = time.monotonic()
while p.poll() is None and not reached():
    if time.monotonic() - t0 > 300:
        p.kill()
        sys.exit(f"{path} never got there")
    time.sleep(0.005)
p.send_signal(signal.SIGKILL)
sys.exit(0 if p.wait() == -signal.SIGKILL else "it ended before the kill")
"""


# Runs documents one after another in one interpreter, as a notebook or the README would be
# run, with the suite's strictness (rank promotion raises, no display): each document's code
# blocks in order, in a namespace of its own, in its own directory. One interpreter, so the
# documents share what they compile (the tiny train step, the planner's programs) and pay
# JAX's import once. A failing block ends its document, not the others. argv: a JSON file
# {"docs": [{"name": ..., "cwd": ..., "blocks": [[name, source], ...]}, ...], "out": path};
# writes {document name: "" or the failing block's name and traceback} to "out".
RUN_BLOCKS = """
import json, os, sys, traceback
spec = json.load(open(sys.argv[1]))
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import jax
jax.config.update("jax_numpy_rank_promotion", "raise")
errors = {}
for doc in spec["docs"]:
    os.chdir(doc["cwd"])
    scope, errors[doc["name"]] = {"__name__": "__notebook__"}, ""
    for name, src in doc["blocks"]:
        try:
            exec(compile(src, name, "exec"), scope)
        except BaseException:
            errors[doc["name"]] = f"{name} failed:\\n" + traceback.format_exc()[-4000:]
            break
    del scope
    plt.close("all")
json.dump(errors, open(spec["out"], "w"))
"""


class Background:
    """Work that is other processes, started when the session starts and run one job after
    another in a thread, so that it overlaps the tests before the one that needs it.

    A test names its job with ``@pytest.mark.background.with_args(job)`` (given a bare
    callable, a mark decorates it) and gets what ``job(ctx)`` returned, or what it raised,
    from ``background.result(job)``. ``ctx`` has ``tmp`` (a fresh directory), ``popen``
    (``subprocess.Popen`` whose process, and what it starts, is killed if the session ends
    first), ``kill_when``, ``run_blocks``, ``run_documents`` and ``fake_dataset``. A job only
    starts and watches subprocesses: JAX work in this process would land in the middle of
    another test (and in what the tests that count compilations count). Under pytest-xdist,
    or for a test not collected at the start, the job starts when its test asks for it."""

    def __init__(self):
        self._pool = None
        self._futures = {}
        self._procs = []
        self._root = None
        self._closed = False
        self._lock = threading.Lock()
        self.seconds = {}  # job name -> wall seconds, for the session's summary

    def submit(self, job):
        if job not in self._futures:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="background")
                self._root = Path(tempfile.mkdtemp(prefix="rgm-jax-background-"))
            tmp = self._root / job.__name__
            tmp.mkdir()
            ctx = types.SimpleNamespace(tmp=tmp, popen=self._popen, kill_when=self._kill_when,
                                        run_blocks=self._run_blocks,
                                        run_documents=self._run_documents,
                                        fake_dataset=write_fake_dataset)
            self._futures[job] = self._pool.submit(self._timed, job, ctx)
        return self._futures[job]

    def _timed(self, job, ctx):
        t = time.monotonic()
        try:
            return job(ctx)
        finally:
            self.seconds[job.__name__] = time.monotonic() - t

    def result(self, job):
        return self.submit(job).result()

    def _popen(self, *args, **kwargs) -> subprocess.Popen:
        with self._lock:
            if self._closed:  # the session ended while the job ran: start nothing more
                raise RuntimeError("the test session is over")
            # a session of its own: closing kills the process group, what it started too
            p = subprocess.Popen(*args, start_new_session=True, **kwargs)
            self._procs.append(p)
        return p

    def _kill_when(self, cmd, path, needle="", count=0, env=None) -> str:
        """Run ``cmd`` and SIGKILL it once ``path`` holds ``count`` lines with ``needle`` (or,
        with ``count`` 0, once it exists); "" when it was killed so, else what went wrong."""
        p = self._popen([sys.executable, "-c", KILL_WHEN, str(path), needle, str(count), *cmd],
                        env=env, stderr=subprocess.PIPE, text=True)
        err = p.communicate(timeout=900)[1]
        return "" if p.returncode == 0 else err.strip()[-2000:] or f"exit {p.returncode}"

    def _run_documents(self, docs, tmp) -> dict[str, str]:
        """Run ``{name: (cwd, [(block name, source), ...])}`` in one child process, each
        document's blocks in order in a namespace of its own with ``cwd`` its working
        directory (``RUN_BLOCKS``): per document, "" when every block ran, else the failing
        block's name and traceback (every document's, when the process itself failed)."""
        spec, out = Path(tmp) / "documents.json", Path(tmp) / "errors.json"
        spec.write_text(json.dumps(dict(out=str(out), docs=[
            dict(name=n, cwd=str(cwd), blocks=[list(b) for b in blocks])
            for n, (cwd, blocks) in docs.items()])))
        p = self._popen([sys.executable, "-c", RUN_BLOCKS, str(spec)], stdout=subprocess.DEVNULL,
                        stderr=subprocess.PIPE, text=True)
        err = p.communicate(timeout=1800)[1]
        if p.returncode == 0 and out.exists():
            return json.loads(out.read_text())
        return dict.fromkeys(docs, err.strip()[-5000:] or f"exit {p.returncode}")

    def _run_blocks(self, blocks, cwd, tmp) -> str:
        """``_run_documents`` of one document: "" when every block ran, else the failing
        block's name and traceback."""
        return self._run_documents({"blocks": (cwd, blocks)}, tmp)["blocks"]

    def close(self):
        with self._lock:
            self._closed = True
        for p in self._procs:
            if p.poll() is None:  # not reaped, so the group is still its own
                os.killpg(p.pid, signal.SIGKILL)
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            shutil.rmtree(self._root, ignore_errors=True)


BACKGROUND = Background()


def pytest_configure(config):
    config.addinivalue_line("markers", "background(job): the test's work runs as a background "
                            "job from the start of the session (tests/conftest.py)")


def pytest_collection_modifyitems(session, config, items):
    """Tests that wait on a background job run after the others (in their own order), so
    this process works through the in-process tests while the jobs run, instead of waiting
    on a job early in the file order."""
    items.sort(key=lambda item: item.get_closest_marker("background") is not None)


def pytest_collection_finish(session):
    if hasattr(session.config, "workerinput") or session.config.option.collectonly:
        return
    for item in session.items:  # in the order the tests will ask for them
        if (m := item.get_closest_marker("background")) is not None:
            BACKGROUND.submit(m.args[0])


def pytest_sessionfinish(session):
    BACKGROUND.close()


@pytest.fixture(scope="session")
def background():
    """The session's ``Background``: ``background.result(job)``."""
    return BACKGROUND


def _mapped_regions() -> tuple[int, int] | None:
    """Memory mappings this process holds and the kernel's limit on them (Linux), else None."""
    try:
        with open("/proc/self/maps") as f:
            n = sum(1 for _ in f)
        return n, int(Path("/proc/sys/vm/max_map_count").read_text())
    except (OSError, ValueError):
        return None


@pytest.fixture(autouse=True)
def _release_programs_near_the_map_limit():
    """Drops JAX's compiled programs after a test once this process holds more than half the
    memory mappings the kernel allows it.

    XLA:CPU maps every kernel it compiles into memory of its own (code, constants, data:
    three mappings each), and keeps them while the program is cached. The suite compiles
    thousands of programs in one process; past ``vm.max_map_count`` (65530 by default) the
    next compilation cannot map its code and the process dies inside the compiler (SIGSEGV or
    SIGABRT, with no Python error). Clearing the caches unmaps them; a later test that needs
    a dropped program compiles it again."""
    yield
    held = _mapped_regions()
    if held is not None:
        MAPS["most"] = max(MAPS["most"], held[0])
        if held[0] > held[1] // 2:
            jax.clear_caches()
            gc.collect()
            MAPS["releases"] += 1


MAPS = {"most": 0, "releases": 0}

# Per test file: tests, wall seconds, JAX compile seconds (trace, lowering and XLA compile, as
# JAX reports them, rgm_jax.timing) and XLA programs compiled, for the session's summary: what
# the suite's time goes to, chosen from measurements (pytest's --durations gives the tests).
FILES: dict[str, list[float]] = {}
TESTS: list[tuple[str, float, float, int]] = []  # with RGM_JAX_TEST_TIMES=path, written there
_PROGRAMS = [0]


def _count_program(event: str, seconds: float, **_) -> None:
    if event == "/jax/core/compile/backend_compile_duration":
        _PROGRAMS[0] += 1


jax.monitoring.register_event_duration_secs_listener(_count_program)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    from rgm_jax import timing

    t, c, n = time.monotonic(), timing.compile_seconds(), _PROGRAMS[0]
    yield
    t, c, n = time.monotonic() - t, timing.compile_seconds() - c, _PROGRAMS[0] - n
    row = FILES.setdefault(item.path.name, [0, 0.0, 0.0, 0])
    for k, v in enumerate((1, t, c, n)):
        row[k] += v
    TESTS.append((item.nodeid, round(t, 2), round(c, 2), n))


def pytest_terminal_summary(terminalreporter):
    if TESTS and (out := os.environ.get("RGM_JAX_TEST_TIMES")):  # every test's row, as JSON
        Path(out).write_text(json.dumps(
            [dict(zip(("test", "wall_s", "compile_s", "programs"), r, strict=True)) for r in TESTS],
            indent=0))
    if FILES:
        rows = sorted(FILES.items(), key=lambda kv: -kv[1][1])
        terminalreporter.write_sep("-", "time by test file (this process; background jobs "
                                   "below): tests, wall s, JAX compile s, programs compiled")
        for name, (n, wall, comp, progs) in rows:
            terminalreporter.write_line(f"{name:32s} {n:4d} {wall:8.1f} {comp:8.1f} {progs:6d}")
        tot = [sum(r[k] for _, r in rows) for k in range(4)]
        terminalreporter.write_line(f"{'all':32s} {tot[0]:4d} {tot[1]:8.1f} {tot[2]:8.1f} "
                                    f"{tot[3]:6d}")
    if BACKGROUND.seconds:  # what the second core spent, beside the in-process tests
        jobs = sorted(BACKGROUND.seconds.items(), key=lambda kv: -kv[1])
        terminalreporter.write_line(
            f"background jobs: {sum(BACKGROUND.seconds.values()):.0f} s in all; "
            + ", ".join(f"{n} {s:.0f} s" for n, s in jobs))
    if MAPS["most"]:
        terminalreporter.write_line(
            f"memory mappings: at most {MAPS['most']} after a test; compiled programs released "
            f"{MAPS['releases']} times (tests/conftest.py)")


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    """The fake tiny dataset's directory (read-only: tests that change it copy it first)."""
    return write_fake_dataset(tmp_path_factory.mktemp("fake"))


@pytest.fixture(scope="session")
def full_run(dataset, tmp_path_factory):
    """``(run directory, fit's result)`` of ``TINY_RUN`` on ``dataset`` (read-only)."""
    out = tmp_path_factory.mktemp("run") / "full"
    return out, train_loop.fit(TINY_RUN, TINY_MODEL, TINY_HYPER, dataset, out, progress=False)


def metrics_lines(path, kind="train") -> list[dict]:
    """The records of one kind in a run's metrics.jsonl."""
    return [r for r in map(json.loads, path.read_text().splitlines()) if r["kind"] == kind]


def state_leaves(state) -> list[np.ndarray]:
    """A TrainState's arrays (its key as raw data), to compare two states bit for bit."""
    st = state.replace(key=jax.random.key_data(state.key))
    return [np.asarray(x) for x in jax.tree.leaves(st)]


@pytest.fixture(scope="session")
def tiny():
    """The configs ``dataset`` and ``full_run`` use: ``tiny.model``, ``tiny.run``,
    ``tiny.hyper``."""
    import types

    return types.SimpleNamespace(model=TINY_MODEL, run=TINY_RUN, hyper=TINY_HYPER)


@pytest.fixture(scope="session")
def fake_dataset():
    """``fake_dataset(root)`` writes a fresh fake dataset into ``root`` (for tests that change
    it) and returns ``root``."""
    return write_fake_dataset


@pytest.fixture(scope="session")
def run_files():
    """Readers of a run's files: ``run_files.lines(path, kind)``, ``run_files.leaves(state)``."""
    import types

    return types.SimpleNamespace(lines=metrics_lines, leaves=state_leaves)


@pytest.fixture(scope="session")
def tiny_batch():
    """Four 32 x 32 problems of random clutter, start and goal squares in opposite corners, a
    diagonal band as the ground truth: float32 batches for the tiny train step."""
    B, S = 4, TINY_MODEL.size
    rng = np.random.default_rng(0)
    occ = rng.random((B, S, S, 1)) > 0.8
    state = np.zeros((B, S, S, 2), np.float32)
    state[:, 3:6, 3:6, 0] = 1
    state[:, -6:-3, -6:-3, 1] = 1
    heur = np.zeros((B, S, S, 1), np.float32)
    for b in range(B):  # a diagonal band from start to goal
        for i in range(S):
            heur[b, i, max(0, i - 2) : i + 3, 0] = 1
    heur *= ~occ
    return dict(
        map=np.asarray(occ, np.float32), state=np.asarray(state), heuristic=np.asarray(heur)
    )
