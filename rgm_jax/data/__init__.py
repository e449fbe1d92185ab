"""The data stage: map families and map files, start/goal problems, ground truth, and datasets
on disk behind one door (``open``)."""

from rgm_jax.data.builder import build
from rgm_jax.data.config import PRESETS, SPLITS, DatasetConfig, SplitSpec
from rgm_jax.data.dataset import CorruptShardError, Dataset, Shard, load, open
from rgm_jax.data.loader import batches, symmetry

__all__ = [
    "PRESETS",
    "SPLITS",
    "CorruptShardError",
    "Dataset",
    "DatasetConfig",
    "Shard",
    "SplitSpec",
    "batches",
    "build",
    "load",
    "open",
    "symmetry",
]
