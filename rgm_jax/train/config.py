"""The model's configs: what fixes a shape or a trace, and what does not.

- ``ModelConfig`` (frozen dataclass; presets ``PRESETS["tiny" | "small" | "paper"]``): everything
  that fixes a shape or a trace (sizes, widths, T, noise kind, loss form, scan unroll).
- ``Hyper`` (``flax.struct.dataclass``, all leaves float32 arrays): what changes no shape
  (learning rates of G, D1, D2; Adam's b1/b2; the real-label target of one-sided label
  smoothing; the weight-clipping bound; the adversarial and pixel loss weights). A stacked
  ``Hyper`` (``Hyper.stack``) with a stacked ``TrainState`` is a sweep (``train/sweep.py``).
  Learning rates are applied as ``-lr * scale_by_adam(grads)`` with the lr (and b1, b2) read from
  ``state.hyper`` inside the step, so they can be vmapped; the Adam moments in the opt states
  do not depend on them.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence

import jax
import jax.numpy as jnp
from flax import struct

from rgm_jax.models.batch_norm import GRADS as BN_GRADS
from rgm_jax.models.phase_conv import MODES as G_CONVS
from rgm_jax.models.space_to_depth import MODES as D_CONVS
from rgm_jax.models.thin_conv import MODES as THIN_CONVS

ARCHS = ("rgm", "unet")


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    name: str = "tiny"
    size: int = 32  # model input s x s (the paper: 64)
    in_width: int = 8  # each of the q, m, z input CBRs
    enc_widths: tuple[int, ...] = (8, 8, 8)  # CBRs at strides 2, 2, 1 -> (s/4, s/4, C)
    n_res: int = 1
    dec_widths: tuple[int, ...] = (8, 8)  # (resize x2 + CBR) twice, then a conv to 1 channel
    T: int = 2
    unroll: int | None = None  # lax.scan unroll; None = fully unrolled (best on XLA:CPU)
    noise: str = "uniform"  # p_z: "uniform" on [0, 1) or "normal"; shape [B, s, s, 1]
    d_branch_widths: tuple[int, ...] = (8, 16)  # stride-2 CBLRs per branch, then attention
    d_trunk_widths: tuple[int, ...] = (16, 32)  # stride-2 CBLRs after the concat, then attention
    saturating: bool = True  # the paper's log(1 - D(G)); False: non-saturating -log D(G)
    bn_momentum: float = 0.9  # running-average decay (PyTorch's momentum 0.1)
    step_stats: bool = True  # BatchNorm running averages per recurrence step (models/per_step)
    step_gru: bool = False  # GRU weights per recurrence step (the paper's figure)
    T_infer: int | None = None  # steps run at inference (None: T); steps past T reuse step T's
    bn_grad: str = "analytic"  # BatchNorm's gradient: closed form, or "autodiff" (the same math)
    d_conv: str = "space_to_depth"  # D's stride-2 convs folded, or "direct" (the same math)
    g_conv: str = "phases"  # G's stride-2 and resize convs by phases, or "direct" (the same math)
    thin_conv: str = "taps"  # convs from or to <= 2 channels by taps, or "direct" (the same)
    # The model study's arms (docs/model.md, "The model study"): which generator ("rgm", the
    # recurrent one, or "unet", one pass with skips at ``unet_widths``, T = 1), whether the
    # discriminators take part (False: none is trained or called, G learns from its pixel and
    # path terms alone, and a step costs G's passes only), and the path term's relaxation
    # rounds (0: no path term; its weight is Hyper.path_weight).
    arch: str = "rgm"
    unet_widths: tuple[int, ...] = (16, 32, 64)
    adversarial: bool = True
    path_iters: int = 0

    def __post_init__(self):
        for f in ("T", "size"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"ModelConfig.{f}={v!r}: must be a positive int")
        if self.bn_grad not in BN_GRADS:
            raise ValueError(f"ModelConfig.bn_grad={self.bn_grad!r}: expected one of {BN_GRADS}")
        if self.d_conv not in D_CONVS:
            raise ValueError(f"ModelConfig.d_conv={self.d_conv!r}: expected one of {D_CONVS}")
        if self.g_conv not in G_CONVS:
            raise ValueError(f"ModelConfig.g_conv={self.g_conv!r}: expected one of {G_CONVS}")
        if self.thin_conv not in THIN_CONVS:
            raise ValueError(f"ModelConfig.thin_conv={self.thin_conv!r}: expected one of "
                             f"{THIN_CONVS}")
        if self.arch not in ARCHS:
            raise ValueError(f"ModelConfig.arch={self.arch!r}: expected one of {ARCHS}")
        if self.arch == "unet" and self.T != 1:
            raise ValueError(f"ModelConfig.T={self.T}: a U-Net (arch='unet') makes one pass, "
                             "so T must be 1")
        if (not isinstance(self.path_iters, int) or isinstance(self.path_iters, bool)
                or self.path_iters < 0):
            raise ValueError(f"ModelConfig.path_iters={self.path_iters!r}: must be an int >= 0")
        if self.T_infer is not None and (not isinstance(self.T_infer, int)
                                         or self.T_infer < self.T):
            raise ValueError(f"ModelConfig.T_infer={self.T_infer!r}: must be None or an int "
                             f">= T={self.T} (inference runs at least the trained steps)")

    @property
    def infer_steps(self) -> int:
        return self.T if self.T_infer is None else self.T_infer

    @property
    def scan_unroll(self) -> int:
        return self.T if self.unroll is None else self.unroll

    def to_json(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_json(cls, d: dict) -> ModelConfig:
        # Configs saved before per-step statistics existed describe models without them.
        d = {"step_stats": False, **d}
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


PRESETS = {
    # seconds on a CPU: the tests' preset (the dataset's tiny preset is 32 x 32). XLA's direct
    # convs: at these sizes the phases' and the taps' extra ops cost compile time, which is
    # what this preset's users (the tests) wait for
    "tiny": ModelConfig(g_conv="direct", thin_conv="direct"),
    # 64 x 64, narrower than the paper, meant for a laptop CPU
    "small": ModelConfig(
        name="small",
        size=64,
        in_width=16,
        enc_widths=(32, 64, 64),
        n_res=2,
        dec_widths=(32, 16),
        T=3,
        d_branch_widths=(16, 32),
        d_trunk_widths=(64, 128),
        saturating=False,  # with HYPER_PRESETS["small"]: see there
    ),
    # the paper's sizes: (16, 16, 256) after the encoder, six residual blocks, (4, 4, 512) in the
    # discriminators. T is not given in the paper; 5 (the reference PyTorch implementation's).
    # The input CBR width (32) and the decoder widths are not given either.
    "paper": ModelConfig(
        name="paper",
        size=64,
        in_width=32,
        enc_widths=(64, 128, 256),
        n_res=6,
        dec_widths=(128, 64),
        T=5,
        d_branch_widths=(64, 128),
        d_trunk_widths=(256, 512),
        step_gru=True,
    ),
}


@struct.dataclass
class Hyper:
    lr_g: float = 2e-4
    lr_d1: float = 2e-4
    lr_d2: float = 2e-4
    b1: float = 0.5  # Adam (DCGAN's); the paper does not name its optimizer
    b2: float = 0.999
    eps: float = 1e-8  # Adam's epsilon
    real_target: float = 0.9  # one-sided label smoothing (the paper: 0.9)
    clip: float = 1.0  # D weight-clipping bound; the paper gives no value (WGAN used 0.01, which
    # with BatchNorm scales clipped to 0.01 left a tiny D unable to tell real from fake)
    adv_weight: float = 1.0
    pixel_weight: float = 0.0  # supervised pixel BCE; off in the paper
    d1_weight: float = 1.0  # G's weights on D1's (safety) and D2's (connectivity) terms;
    d2_weight: float = 1.0  # 0 trains G against one discriminator (an ablation)
    path_weight: float = 0.0  # the path term's weight (ModelConfig.path_iters > 0 computes it)

    def as_arrays(self) -> Hyper:
        return jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), self)

    @staticmethod
    def stack(hypers: Sequence[Hyper]) -> Hyper:
        """K settings -> one Hyper whose leaves are [K] arrays (for ``init_sweep``)."""
        return jax.tree.map(lambda *x: jnp.stack([jnp.asarray(v, jnp.float32) for v in x]), *hypers)


# What each preset trains with. ``small`` departs from the paper (docs/model.md has the
# numbers): with the paper's losses alone the held-out IoU fell below an all-free-space guess
# within 300 steps; a pixel term weighted 100 (per-pixel gradients of a mean BCE are ~100x
# smaller than the discriminators') and G's lr 1e-3 learn with the adversarial term kept.
HYPER_PRESETS = {
    "tiny": Hyper(),
    "small": Hyper(lr_g=1e-3, pixel_weight=100.0),
    "paper": Hyper(),
}

