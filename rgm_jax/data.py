"""The dataset: presets, a resumable sharded build, and a batch iterator for training.

A dataset directory holds ``manifest.json`` and shards ``{split}-{family}-{k:04d}.npz``. Every
(split, family, map index) has its own key, ``fold_in`` of the seed, so a shard's content does
not depend on which other shards exist: a killed build rerun with the same command writes the
missing shards byte for byte as an uninterrupted build would.

No map layout appears twice in a dataset: splits are taken in the order train, val, test, and
a map whose layout an earlier map of its family already has is redrawn from a follow-up key
(``layout_attempts``; maps cost milliseconds, so every build works the plan out in full). A
family with few layouts (gaps) would otherwise put a training map into the test split.

Shard arrays (P problems on M maps): ``maps`` bool [M, h, w] at the planning resolution,
``maps_model`` bool [M, s, s] and ``heuristic`` uint8 [P, s, s] (0..255) at the model
resolution s, ``map_index`` int32 [P] (into ``maps``), ``start``, ``goal`` float32 [P, 2] at
the planning resolution, ``quality`` float32 [P] (rrt50: the runs' success rate).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import zlib
from pathlib import Path

import jax
import numpy as np

from rgm_jax import ground_truth, maps, problems
from rgm_jax.ground_truth import GroundTruthConfig
from rgm_jax.infer import model_maps, state_images
from rgm_jax.io_utils import sha256, write_json_atomic, write_npz_atomic
from rgm_jax.problems import ProblemConfig

FORMAT_VERSION = 1


@dataclasses.dataclass(frozen=True)
class SplitSpec:
    """``maps`` maps of ``family`` with ``pairs`` start/goal problems each."""

    split: str
    family: str
    maps: int
    pairs: int


@dataclasses.dataclass(frozen=True)
class DatasetConfig:
    name: str
    parts: tuple[SplitSpec, ...]
    plan_res: int = 64  # the planner's grid (the paper: 201)
    model_res: int = 64  # the network's input (the paper: 64)
    gt: GroundTruthConfig = GroundTruthConfig()
    problem: ProblemConfig = ProblemConfig()
    split: maps.MapSplit = maps.MapSplit()
    problems_per_shard: int = 256
    seed: int = 0

    def to_json(self) -> dict:
        """The resolved config as plain JSON values (tuples become lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))


SPLITS = ("train", "val", "test")  # the order in which layouts are claimed


def _parts(train_maps, train_pairs, test_maps, test_pairs, split: maps.MapSplit | None = None,
           val_maps: int = 0, val_pairs: int = 0):
    """Training maps of the training families; validation and test maps of every family."""
    split = split or maps.MapSplit()
    train = tuple(
        SplitSpec("train", f, m, p)
        for f, m, p in zip(split.train, train_maps, train_pairs, strict=True)
    )
    every = split.train + split.unseen
    val = tuple(SplitSpec("val", f, val_maps, val_pairs) for f in every) if val_maps else ()
    test = tuple(SplitSpec("test", f, test_maps, test_pairs) for f in every)
    return train + val + test


PRESETS = {
    "tiny": DatasetConfig(
        "tiny",
        _parts((2, 2, 2), (2, 2, 2), 1, 2),
        plan_res=32,
        model_res=32,
        gt=GroundTruthConfig(runs=8, iterations=3000),
        problems_per_shard=8,
    ),
    # The shipped checkpoint's dataset (79 training maps, no validation split).
    "small_v1": DatasetConfig("small_v1", _parts((40, 17, 22), (8, 20, 8), 4, 8)),
    # Room to generalise: 500 maps of each training family (10 500 problems), a validation
    # split of 32 maps and a test split of 64 maps of every family, 4 problems each.
    "small": DatasetConfig("small", _parts((500, 500, 500), (7, 7, 7), 64, 4,
                                           val_maps=32, val_pairs=4)),
    # The paper's training set: 200 / 83 / 112 maps with 20 / 50 / 20 pairs, planned at 201;
    # validation and test splits of 32 maps of every family, 4 problems each, as ``small``'s.
    "paper": DatasetConfig(
        "paper",
        _parts((200, 83, 112), (20, 50, 20), 32, 4, val_maps=32, val_pairs=4),
        plan_res=201,
        gt=GroundTruthConfig(iterations=30000, downsample="max"),
    ),
}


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


def layout_hash(occ) -> str:
    """A map's identity: the sha256 of its occupancy grid (shape and cells)."""
    occ = np.asarray(occ, bool)
    return hashlib.sha256(str(occ.shape).encode() + np.packbits(occ).tobytes()).hexdigest()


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
    heur = ground_truth.to_model_res(mask[keep], s, cfg.gt.downsample) * ~maps_model[owner[keep]]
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


# Config fields added after datasets were built with this format, and the value that
# reproduces those builds: a manifest without one is the same config with it.
_ADDED_FIELDS = {("gt", "downsample"): "area"}


def _upgraded(config: dict | None) -> dict | None:
    if config is None:
        return None
    out = json.loads(json.dumps(config))
    for (sec, k), v in _ADDED_FIELDS.items():
        out.setdefault(sec, {}).setdefault(k, v)
    return out


def build(cfg: DatasetConfig, out: str | os.PathLike, progress: bool = True) -> dict:
    """Build (or finish building) the dataset in ``out``; returns the manifest.

    Shards already listed in ``out/manifest.json`` with a matching hash are kept; a missing
    shard, or one whose bytes no longer match its hash, is (re)built. The manifest is rewritten
    atomically after every shard, so a killed build loses at most the shard in progress.
    """
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    mpath = out / "manifest.json"
    done = {}
    if mpath.exists():
        old = json.loads(mpath.read_text())
        if _upgraded(old.get("config")) != cfg.to_json():
            raise ValueError(
                f"{mpath}: built with another config (preset "
                f"{old.get('config', {}).get('name')!r}); use a new --out"
            )
        done = {s["file"]: s for s in old.get("shards", [])}
    plan = shard_plan(cfg)
    attempts = layout_attempts(cfg)
    shards = []
    for name, part, idx in tqdm(plan, desc=f"data {cfg.name}", disable=not progress):
        f = f"{name}.npz"
        prev = done.get(f)
        if prev is not None and (out / f).exists() and sha256(out / f) == prev["sha256"]:
            shards.append(prev)
            continue
        arrays, report = build_shard(cfg, part, idx, attempts[part.split, part.family])
        digest = write_npz_atomic(out / f, arrays)
        shards.append(
            dict(
                file=f,
                split=part.split,
                family=part.family,
                maps=[idx.start, idx.stop],
                sha256=digest,
                **report,
            )
        )
        _write_manifest(mpath, cfg, shards, complete=False)
    return _write_manifest(mpath, cfg, shards, complete=True)


def _write_manifest(path: Path, cfg: DatasetConfig, shards: list[dict], complete: bool) -> dict:
    counts: dict = {}
    for s in shards:
        c = counts.setdefault(s["split"], {}).setdefault(
            s["family"], dict(maps=0, problems=0, kept=0, dropped=0)
        )
        c["maps"] += s["maps"][1] - s["maps"][0]
        for k in ("problems", "kept", "dropped"):
            c[k] += s[k]
    man = dict(
        format=FORMAT_VERSION,
        complete=complete,
        # every shard the build makes, so that a split can be read before the others are done
        plan=[dict(file=f"{name}.npz", split=p.split, family=p.family)
              for name, p, _ in shard_plan(cfg)],
        config=cfg.to_json(),
        counts=counts,
        ground_truth=cfg.gt.method,
        seed=cfg.seed,
        resolution=dict(plan=cfg.plan_res, model=cfg.model_res),
        shards=shards,
    )
    write_json_atomic(path, man)
    return man


class CorruptShardError(ValueError):
    """A shard whose bytes do not match the manifest's hash (the message names it)."""


def load(root: str | os.PathLike, split: str = "train", families=None) -> dict:
    """Every kept problem of ``split`` (optionally only ``families``), checked against the
    manifest's hashes: dict of arrays as in a shard, with ``maps_model`` gathered per problem
    (``[P, s, s]``) and ``family`` names per problem."""
    root = Path(root)
    mpath = root / "manifest.json"
    if not mpath.exists():
        raise FileNotFoundError(f"{mpath}: no dataset manifest (build one with rgm-jax data build)")
    man = json.loads(mpath.read_text())
    if not man.get("complete"):
        # an unfinished build: the splits it has finished can be read (the plan, which older
        # manifests lack, lists every shard the build makes)
        plan = man.get("plan")
        want = None if plan is None else {
            p["file"] for p in plan
            if p["split"] == split and (families is None or p["family"] in families)}
        if want is None or not want <= {s["file"] for s in man["shards"]}:
            raise ValueError(f"{mpath}: the build did not finish the {split!r} split; run the "
                             "same build command again")
    parts: dict[str, list] = {}
    for s in man["shards"]:
        if s["split"] != split or (families is not None and s["family"] not in families):
            continue
        f = root / s["file"]
        if not f.exists() or sha256(f) != s["sha256"]:
            raise CorruptShardError(
                f"{f}: missing or its sha256 does not match manifest.json; "
                "rerun the build command to rebuild it"
            )
        with np.load(f) as z:
            P = len(z["start"])
            parts.setdefault("maps_model", []).append(z["maps_model"][z["map_index"]])
            for k in ("heuristic", "start", "goal", "quality"):
                parts.setdefault(k, []).append(z[k])
            parts.setdefault("family", []).append(np.array([s["family"]] * P))
    if not parts:
        raise ValueError(f"{root}: no problems for split={split!r}, families={families}")
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["scale"] = np.float32(man["resolution"]["model"] / man["resolution"]["plan"])
    return out


def symmetry(x_BxSxSxC: np.ndarray, k_B: np.ndarray) -> np.ndarray:
    """Sample b of ``x`` under symmetry ``k_B[b]`` of the square (0..7): ``k % 4`` quarter
    turns (``np.rot90`` over rows and columns), then a left-right flip when ``k >= 4``. In
    continuous (x, y) coordinates of an s-cell side, a quarter turn maps (x, y) to (y, s - x)
    and the flip maps (x, y) to (s - x, y). Exact: cells are only moved."""
    out = np.empty_like(x_BxSxSxC)
    for k in np.unique(k_B):
        sel = k_B == k
        y = np.rot90(x_BxSxSxC[sel], int(k) % 4, axes=(1, 2))
        out[sel] = y[:, :, ::-1] if k >= 4 else y
    return out


def batches(data: dict, key: jax.Array, batch_size: int, *, disk_radius: float = 2.0,
            start: int = 0, augment: bool = False):
    """Endless shuffled batches (a new permutation each epoch, from ``key``), each a dict of
    float32 in [0, 1]: ``map [B, s, s, 1]``, ``state [B, s, s, 2]``, ``heuristic [B, s, s, 1]``.
    The last partial batch of an epoch is dropped so every batch has the same shape. Batch i
    depends only on (data, key, batch_size, i): ``start=n`` yields from the n-th batch on, as
    an iterator that had already yielded n batches would (a resumed run sees the same data).

    ``augment``: every problem of an epoch is shown under one of the 8 symmetries of the
    square (``symmetry``; map, state and ground truth together), drawn per epoch from ``key``.
    The ground truth stays exact: a rotated or mirrored map has the rotated or mirrored
    optimal paths."""
    P = len(data["start"])
    if P < batch_size:
        raise ValueError(f"batch_size={batch_size} exceeds the {P} problems selected")
    s = data["heuristic"].shape[-1]
    scale = float(data["scale"])
    per_epoch = P // batch_size
    epoch, i0 = divmod(start, per_epoch)
    while True:
        k_epoch = jax.random.fold_in(key, epoch)
        perm = np.asarray(jax.random.permutation(k_epoch, P))
        if augment:  # a device call an epoch: made only when used
            sym = np.asarray(jax.random.randint(jax.random.fold_in(k_epoch, 1), (P,), 0, 8))
        for i in range(i0 * batch_size, per_epoch * batch_size, batch_size):
            b = perm[i : i + batch_size]
            out = dict(
                map=data["maps_model"][b, ..., None].astype(np.float32),
                state=state_images(
                    data["start"][b] * scale, data["goal"][b] * scale, s, disk_radius
                ),
                heuristic=(data["heuristic"][b, ..., None] / np.float32(255)),
            )
            if augment:
                out = {k: symmetry(v, sym[b]) for k, v in out.items()}
            yield out
        epoch, i0 = epoch + 1, 0
