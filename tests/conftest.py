"""Shared fixtures: a stand-in for the tiny dataset, a tiny trained run, and readers of a run's
files. Session-scoped, so the compiled train step and the run are made once for the suite.

Tests run with ``jax_numpy_rank_promotion="raise"``: an implicit broadcast between arrays of
different ranks is an error here, so a shape bug cannot hide behind broadcasting.
"""

import json

import jax
import numpy as np
import pytest

from rgm_jax import data, train, train_loop

jax.config.update("jax_numpy_rank_promotion", "raise")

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
        shards.append(dict(file=f, split=split, family=fam, maps=[0, P], problems=P, kept=P,
                           dropped=0, dropped_quality=[],
                           sha256=data._write_npz_atomic(root / f, arrays)))
    data._write_manifest(root / "manifest.json", cfg, shards, complete=True)
    return root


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
