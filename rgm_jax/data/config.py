"""What a dataset is made of: its config (the parts, resolutions, ground truth, problems and
family split), the presets, and the on-disk format's version."""

from __future__ import annotations

import dataclasses
import json

from rgm_jax.data import maps
from rgm_jax.data.ground_truth import GroundTruthConfig
from rgm_jax.data.problems import ProblemConfig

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

    @classmethod
    def from_json(cls, d: dict) -> DatasetConfig:
        """The config ``to_json`` wrote (fields added since filled in as ``upgraded`` does).
        Raises ValueError naming a field this version does not know."""
        d = upgraded(d)
        try:
            return cls(**{**d, "parts": tuple(SplitSpec(**p) for p in d["parts"]),
                          "gt": GroundTruthConfig(**d["gt"]),
                          "problem": ProblemConfig(**d["problem"]),
                          "split": maps.MapSplit(**{k: tuple(v) for k, v in d["split"].items()})})
        except (TypeError, KeyError) as e:
            raise ValueError(f"a dataset config this version cannot read ({e}); rebuild the "
                             "dataset with rgm-jax data build") from e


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


# Config fields added after datasets were built with this format, and the value that
# reproduces those builds: a manifest without one is the same config with it.
_ADDED_FIELDS = {("gt", "downsample"): "area"}


def upgraded(config: dict | None) -> dict | None:
    if config is None:
        return None
    out = json.loads(json.dumps(config))
    for (sec, k), v in _ADDED_FIELDS.items():
        out.setdefault(sec, {}).setdefault(k, v)
    return out
