"""The dataset build: resumable and sharded, every map from a key of its own.

Every (split, family, map index) has its own key, ``fold_in`` of the seed, so a shard's content
does not depend on which other shards exist: a killed build rerun with the same command writes
the missing shards byte for byte as an uninterrupted build would.

No map layout appears twice in a dataset: splits are taken in the order train, val, test, and
a map whose layout an earlier map of its family already has is redrawn from a follow-up key
(``layout_attempts``; maps cost milliseconds, so every build works the plan out in full). A
family with few layouts (gaps) would otherwise put a training map into the test split.
"""

from __future__ import annotations

import dataclasses
import os
import zlib
from pathlib import Path

import jax
import numpy as np

from rgm_jax.data import dataset, ground_truth, maps, problems
from rgm_jax.data.config import SPLITS, DatasetConfig, SplitSpec
from rgm_jax.data.dataset import Dataset
from rgm_jax.encodings import layout_hash, model_maps, to_model_res
from rgm_jax.io_utils import sha256, write_npz_atomic


def _key(cfg: DatasetConfig, part: SplitSpec, m: int, attempt: int = 0) -> jax.Array:
    tag = zlib.crc32(f"{part.split}/{part.family}".encode())
    k = jax.random.fold_in(jax.random.fold_in(jax.random.key(cfg.seed), tag), m)
    return k if attempt == 0 else jax.random.fold_in(k, (1 << 21) + attempt)


def _map(cfg: DatasetConfig, part: SplitSpec, m: int, attempt: int):
    """Map ``m`` of ``part`` drawn at ``attempt``: (layout, occupancy at the planning
    resolution, the key of its problems)."""
    k_map, k_prob = jax.random.split(_key(cfg, part, m, attempt))
    lay = maps.layout(part.family, k_map)
    return lay, maps.rasterise(lay, cfg.plan_res), k_prob


def layout_attempts(cfg: DatasetConfig, max_attempts: int = 100) -> dict[tuple[str, str], list]:
    """(split, family) -> per map the first attempt whose layout no earlier map of the family
    has (splits in ``SPLITS`` order, maps in index order)."""
    out = {}
    order = sorted(cfg.parts, key=lambda p: SPLITS.index(p.split))
    for fam in dict.fromkeys(p.family for p in order):
        seen = set()
        for part in (p for p in order if p.family == fam):
            out[part.split, fam] = att = []
            for m in range(part.maps):
                for a in range(max_attempts):
                    h = layout_hash(_map(cfg, part, m, a)[1])
                    if h not in seen:
                        break
                else:
                    raise ValueError(f"{fam}: no new layout for {part.split} map {m} in "
                                     f"{max_attempts} draws; the family has too few layouts "
                                     f"for {cfg.name!r}")
                seen.add(h)
                att.append(a)
    return out


def layout_hashes(cfg: DatasetConfig, split: str, res: int | None = None,
                  attempts: dict | None = None) -> dict[str, set[str]]:
    """family -> the layout hashes of ``split``'s maps rasterised at ``res`` (default: the
    planning resolution), to check two datasets' splits share no layout at either grid."""
    attempts = layout_attempts(cfg) if attempts is None else attempts
    out = {}
    for part in (p for p in cfg.parts if p.split == split):
        out[part.family] = {
            layout_hash(maps.rasterise(_map(cfg, part, m, attempts[split, part.family][m])[0],
                                       res or cfg.plan_res))
            for m in range(part.maps)}
    return out


BUILD_ORDER = ("test", "val", "train")  # the small evaluation splits first: usable sooner


def shard_plan(cfg: DatasetConfig) -> list[tuple[str, SplitSpec, range]]:
    """(shard name, part, map indices) for every shard, in build order: split by split in
    ``BUILD_ORDER`` (a split can be loaded once its own shards are built), parts in config
    order within a split. A shard's content does not depend on the order."""
    out = []
    for part in sorted(cfg.parts, key=lambda p: BUILD_ORDER.index(p.split)):
        per = max(1, cfg.problems_per_shard // part.pairs)
        for k, m0 in enumerate(range(0, part.maps, per)):
            out.append(
                (f"{part.split}-{part.family}-{k:04d}", part, range(m0, min(m0 + per, part.maps)))
            )
    return out


def build_shard(cfg: DatasetConfig, part: SplitSpec, idx: range, attempts=None
                ) -> tuple[dict, dict]:
    """Arrays of one shard and its report (problems dropped, and why). ``attempts``: the maps'
    draws (``layout_attempts(cfg)[part.split, part.family]``; worked out when not given)."""
    R, s = cfg.plan_res, cfg.model_res
    if attempts is None:
        attempts = layout_attempts(cfg)[part.split, part.family]
    occ_M, st, gl, owner = [], [], [], []
    for i, m in enumerate(idx):
        lay, occ, k_prob = _map(cfg, part, m, attempts[m])
        # The paper's bug-trap problems start inside the trap.
        trap = maps.trap_interior(lay, R) if part.family == "bugtrap" else None
        a, b = problems.sample_problems(
            occ, k_prob, part.pairs, cfg.problem, name=f"{part.family} map {m}",
            inside=trap, inside_prob=cfg.problem.trap_start_prob,
        )
        occ_M.append(occ)
        st.append(a)
        gl.append(b)
        owner += [i] * part.pairs
    occ_M = np.stack(occ_M)
    owner = np.asarray(owner, np.int32)
    start, goal = np.concatenate(st), np.concatenate(gl)
    k_gt = jax.random.fold_in(_key(cfg, part, idx.start), 1 << 20)
    mask, quality = ground_truth.compute(occ_M[owner], start, goal, k_gt, cfg.gt)
    keep = (quality >= cfg.gt.min_success) & mask.any(axis=(1, 2))
    maps_model = model_maps(occ_M, s)
    heur = to_model_res(mask[keep], s, cfg.gt.downsample) * ~maps_model[owner[keep]]
    arrays = dict(
        maps=occ_M,
        maps_model=maps_model,
        map_index=owner[keep],
        start=start[keep].astype(np.float32),
        goal=goal[keep].astype(np.float32),
        heuristic=np.round(heur * 255).astype(np.uint8),
        quality=quality[keep].astype(np.float32),
    )
    report = dict(
        problems=int(len(keep)),
        kept=int(keep.sum()),
        dropped=int((~keep).sum()),
        dropped_quality=[round(float(q), 3) for q in quality[~keep]],
    )
    return arrays, report


def build(cfg: DatasetConfig, out: str | os.PathLike, progress: bool = True) -> Dataset:
    """Build (or finish building) the dataset in ``out``; returns it.

    Shards already listed in ``out/manifest.json`` with a matching hash are kept; a missing
    shard, or one whose bytes no longer match its hash, is (re)built. The manifest is rewritten
    atomically after every shard, so a killed build loses at most the shard in progress.
    """
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done = {}
    if (out / dataset.MANIFEST).exists():
        old = dataset.open(out)
        if old.config != cfg:
            raise ValueError(f"{out / dataset.MANIFEST}: built with another config (preset "
                             f"{old.name!r}); use a new --out")
        done = {s.file: s for s in old.shards}
    plan = shard_plan(cfg)
    planned = [dataset.Shard(f"{name}.npz", p.split, p.family, (idx.start, idx.stop), "", {})
               for name, p, idx in plan]
    attempts = layout_attempts(cfg)
    shards = []
    for (_, part, idx), todo in tqdm(list(zip(plan, planned, strict=True)),
                                     desc=f"data {cfg.name}", disable=not progress):
        prev = done.get(todo.file)
        if prev is not None and (out / todo.file).exists() and \
                sha256(out / todo.file) == prev.sha256:
            shards.append(prev)
            continue
        arrays, report = build_shard(cfg, part, idx, attempts[part.split, part.family])
        digest = write_npz_atomic(out / todo.file, arrays)
        shards.append(dataclasses.replace(todo, sha256=digest, report=report))
        dataset.write_manifest(out, cfg, shards, planned, complete=False)
    return dataset.write_manifest(out, cfg, shards, planned, complete=True)
