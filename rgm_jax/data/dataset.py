"""A dataset on disk, behind one door: ``open(root) -> Dataset``.

A dataset directory holds ``manifest.json`` and shards ``{split}-{family}-{k:04d}.npz``. This
module is the only code that reads either (and writes the manifest); everything else holds a
``Dataset``. Shard arrays (P problems on M maps): ``maps`` bool [M, h, w] at the planning
resolution, ``maps_model`` bool [M, s, s] and ``heuristic`` uint8 [P, s, s] (0..255) at the
model resolution s, ``map_index`` int32 [P] (into ``maps``), ``start``, ``goal`` float32 [P, 2]
at the planning resolution, ``quality`` float32 [P] (rrt50: the runs' success rate).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from rgm_jax.data.config import FORMAT_VERSION, DatasetConfig
from rgm_jax.data.ground_truth import GroundTruthConfig
from rgm_jax.io_utils import sha256, write_json_atomic

MANIFEST = "manifest.json"
REBUILD = "rebuild it with rgm-jax data build"


class CorruptShardError(ValueError):
    """A shard whose bytes do not match the manifest's hash (the message names it)."""


@dataclasses.dataclass(frozen=True)
class Shard:
    """One shard as the manifest lists it: ``maps`` is the range of map indices it holds;
    ``report`` the build's counts (problems, kept, dropped and why)."""

    file: str
    split: str
    family: str
    maps: tuple[int, int]
    sha256: str
    report: dict

    def to_json(self) -> dict:
        return dict(file=self.file, split=self.split, family=self.family,
                    maps=list(self.maps), sha256=self.sha256, **self.report)

    @classmethod
    def from_json(cls, d: dict) -> Shard:
        core = ("file", "split", "family", "maps", "sha256")
        return cls(*(d[k] for k in core[:3]), tuple(d["maps"]), d["sha256"],
                   {k: v for k, v in d.items() if k not in core})


@dataclasses.dataclass(frozen=True)
class Dataset:
    """A dataset directory's manifest as attributes; its arrays read (hash-checked) on demand.

    ``planned``: every shard file the build makes (None in manifests from before builds
    recorded it); ``shards``: those built so far (all of them when ``complete``)."""

    root: Path
    config: DatasetConfig
    complete: bool
    shards: tuple[Shard, ...]
    planned: tuple[Shard, ...] | None
    counts: dict

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def seed(self) -> int:
        return self.config.seed

    @property
    def plan_res(self) -> int:
        return self.config.plan_res

    @property
    def model_res(self) -> int:
        return self.config.model_res

    @property
    def ground_truth(self) -> GroundTruthConfig:
        return self.config.gt

    @property
    def train_families(self) -> tuple[str, ...]:
        return tuple(self.config.split.train)

    @property
    def splits(self) -> tuple[str, ...]:
        """The splits with at least one shard built, in the order they first appear."""
        return tuple(dict.fromkeys(s.split for s in self.shards))

    def families(self, split: str) -> tuple[str, ...]:
        """The families with shards in ``split``, sorted."""
        return tuple(sorted({s.family for s in self.shards if s.split == split}))

    def shards_of(self, split: str, families=None) -> tuple[Shard, ...]:
        """The shards of ``split`` (optionally only ``families``). Raises ValueError when an
        unfinished build has not made them all yet."""
        def wanted(s):
            return s.split == split and (families is None or s.family in families)

        if not self.complete:
            want = None if self.planned is None else {s.file for s in self.planned if wanted(s)}
            if want is None or not want <= {s.file for s in self.shards}:
                raise ValueError(f"{self.root / MANIFEST}: the build did not finish the "
                                 f"{split!r} split; run the same build command again")
        return tuple(s for s in self.shards if wanted(s))

    def read(self, shard: Shard, keys=None) -> dict[str, np.ndarray]:
        """A shard's arrays (only ``keys``, when given), after checking its bytes' hash."""
        f = self.root / shard.file
        if not f.exists() or sha256(f) != shard.sha256:
            raise CorruptShardError(f"{f}: missing or its sha256 does not match {MANIFEST}; "
                                    "rerun the build command to rebuild it")
        with np.load(f) as z:
            return {k: z[k] for k in (z.files if keys is None else keys)}

    def load(self, split: str = "train", families=None) -> dict:
        """Every kept problem of ``split`` (optionally only ``families``): a dict of arrays as
        in a shard, with ``maps_model`` gathered per problem (``[P, s, s]``), ``family``
        names per problem and ``scale`` (model cells a planning cell)."""
        parts: dict[str, list] = {}
        for s in self.shards_of(split, families):
            z = self.read(s, ("maps_model", "map_index", "heuristic", "start", "goal",
                              "quality"))
            parts.setdefault("maps_model", []).append(z["maps_model"][z["map_index"]])
            for k in ("heuristic", "start", "goal", "quality"):
                parts.setdefault(k, []).append(z[k])
            parts.setdefault("family", []).append(np.array([s.family] * len(z["start"])))
        if not parts:
            raise ValueError(f"{self.root}: no problems for split={split!r}, "
                             f"families={families}")
        out = {k: np.concatenate(v) for k, v in parts.items()}
        out["scale"] = np.float32(self.model_res / self.plan_res)
        return out

    def plan_maps(self, split: str, family: str) -> tuple[np.ndarray, np.ndarray]:
        """The maps of ``family`` in ``split`` at the planning resolution ``[M, H, W]`` (in
        the split's order) and each kept problem's map ``[P]`` into them, in ``load``'s
        problem order."""
        maps_, ids = [], []
        for s in self.shards_of(split, (family,)):
            z = self.read(s, ("maps", "map_index"))
            ids.append(z["map_index"] + sum(len(m) for m in maps_))
            maps_.append(z["maps"])
        if not maps_:
            raise ValueError(f"{self.root}: no {family!r} maps in the {split!r} split")
        return np.concatenate(maps_), np.concatenate(ids)


def open(root: str | os.PathLike) -> Dataset:  # noqa: A001 - the door's name, as in io.open
    """The dataset in directory ``root``. Raises FileNotFoundError when it has no manifest and
    ValueError for a manifest this version cannot read (the message says how to rebuild)."""
    root = Path(root)
    path = root / MANIFEST
    if not path.exists():
        raise FileNotFoundError(f"{path}: no dataset manifest (build one with rgm-jax data "
                                "build)")
    try:
        man = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not a readable manifest ({e}); {REBUILD}") from e
    if man.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path}: dataset format {man.get('format')!r}, this version reads "
                         f"{FORMAT_VERSION}; {REBUILD}")
    try:
        config = DatasetConfig.from_json(man["config"])
        shards = tuple(Shard.from_json(s) for s in man["shards"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{path}: {e}; {REBUILD}") from e
    planned = man.get("plan")
    if planned is not None:
        planned = tuple(Shard(p["file"], p["split"], p["family"], (0, 0), "", {})
                        for p in planned)
    return Dataset(root, config, bool(man.get("complete")), shards, planned,
                   man.get("counts", {}))


def load(root: str | os.PathLike, split: str = "train", families=None) -> dict:
    """``open(root).load(split, families)``: every kept problem of a split, as arrays."""
    return open(root).load(split, families)


def write_manifest(root: str | os.PathLike, cfg: DatasetConfig, shards: list[Shard],
                   planned: list[Shard], complete: bool) -> Dataset:
    """Write ``root/manifest.json`` atomically for ``shards`` (built so far) of the build that
    makes ``planned``; returns the ``Dataset`` it describes."""
    counts: dict = {}
    for s in shards:
        c = counts.setdefault(s.split, {}).setdefault(
            s.family, dict(maps=0, problems=0, kept=0, dropped=0)
        )
        c["maps"] += s.maps[1] - s.maps[0]
        for k in ("problems", "kept", "dropped"):
            c[k] += s.report[k]
    man = dict(
        format=FORMAT_VERSION,
        complete=complete,
        # every shard the build makes, so that a split can be read before the others are done
        plan=[dict(file=p.file, split=p.split, family=p.family) for p in planned],
        config=cfg.to_json(),
        counts=counts,
        ground_truth=cfg.gt.method,
        seed=cfg.seed,
        resolution=dict(plan=cfg.plan_res, model=cfg.model_res),
        shards=[s.to_json() for s in shards],
    )
    write_json_atomic(Path(root) / MANIFEST, man)
    return open(root)
