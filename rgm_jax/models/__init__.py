"""RGM networks in Flax linen: the recurrent generator and the two conditional discriminators.

Linen keeps parameters and BatchNorm statistics as explicit pytrees handed to ``apply``, so a
train step is a pure function that ``jax.jit`` compiles once and ``jax.vmap`` maps over
hyperparameter settings directly.
"""

from rgm_jax.models.discriminator import CBLR, Discriminator, GroupBatchNorm, SelfAttention
from rgm_jax.models.generator import CBR, ConvGRU, Generator, HorizontalStep, sample_noise
from rgm_jax.models.per_step import StepBatchNorm, StepConv

__all__ = [
    "CBLR",
    "CBR",
    "ConvGRU",
    "Discriminator",
    "Generator",
    "GroupBatchNorm",
    "HorizontalStep",
    "SelfAttention",
    "StepBatchNorm",
    "StepConv",
    "sample_noise",
]
