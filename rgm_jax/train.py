"""Training the RGM: configs, the train state, and one pure, jit-compiled GAN train step.

- ``ModelConfig`` (frozen dataclass; presets ``PRESETS["tiny" | "small" | "paper"]``): everything
  that fixes a shape or a trace (sizes, widths, T, noise kind, loss form, scan unroll).
- ``Hyper`` (``flax.struct.dataclass``, all leaves float32 arrays): what changes no shape
  (learning rates of G, D1, D2; Adam's b1/b2; the real-label target of one-sided label
  smoothing; the weight-clipping bound; the adversarial and pixel loss weights). A stacked
  ``Hyper`` (``Hyper.stack``) with a stacked ``TrainState`` is a sweep: ``sweep_step`` steps
  every member, vmapped on an accelerator and member by member, on threads, on a CPU
  (``sweep_strategy``).
  Learning rates are applied as ``-lr * scale_by_adam(grads)`` with the lr (and b1, b2) read from
  ``state.hyper`` inside the step, so they can be vmapped; the Adam moments in the opt states
  do not depend on them.
- ``TrainState`` (``flax.struct.dataclass``): G's params and batch_stats, D1's and D2's params
  and batch_stats, three Adam states, the step count, the PRNG key, the hyperparameters, and
  the ``ModelConfig`` as a static (non-pytree) field, so ``train_step(state, batch)`` needs no
  other argument and a new config is a new compilation.
- ``train_step(state, batch) -> (state, metrics)``: pure, no host callbacks; the key lives in
  the state and is split inside (so a sweep member k reproduces a single run started from the
  same key). ``train_step_jit`` is it jitted once with ``donate_argnums=0``.

One step, alternating as in the usual PyTorch GAN loop:
1. z ~ p_z; G runs T steps in train mode (its BatchNorm statistics update), kept as a VJP;
2. D1 and D2 each take one call over [real; h_1; ...; h_T] (generated outputs detached, per-group
   BatchNorm statistics, see ``models/discriminator.py``), one Adam step, then weight clipping;
3. G's loss is computed against the *updated* discriminators (train-mode BN, their statistic
   updates from this second pass discarded), the gradient flows back to h_i and the pixel loss's
   logits and through the stored VJP of step 1 to G's params; one Adam step.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import weakref
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import optax
from flax import struct

from rgm_jax import losses
from rgm_jax.models import Discriminator, Generator, sample_noise
from rgm_jax.models.batch_norm import GRADS as BN_GRADS
from rgm_jax.models.phase_conv import MODES as G_CONVS
from rgm_jax.models.space_to_depth import MODES as D_CONVS
from rgm_jax.models.thin_conv import MODES as THIN_CONVS
from rgm_jax.models.unet import UNet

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


@struct.dataclass
class TrainState:
    g_params: dict
    g_stats: dict
    d1_params: dict
    d1_stats: dict
    d2_params: dict
    d2_stats: dict
    g_opt: optax.OptState
    d1_opt: optax.OptState
    d2_opt: optax.OptState
    step: jax.Array
    key: jax.Array
    hyper: Hyper
    config: ModelConfig = struct.field(pytree_node=False, default=PRESETS["tiny"])


def generator(cfg: ModelConfig, steps: int | None = None) -> Generator | UNet:
    """The generator of ``cfg``, running ``steps`` recurrence steps (None: the trained T; a
    U-Net makes its one pass whatever ``steps`` says)."""
    if cfg.arch == "unet":
        return UNet(widths=tuple(cfg.unet_widths), n_mid=cfg.n_res, bn_momentum=cfg.bn_momentum,
                    bn_grad=cfg.bn_grad, conv=cfg.g_conv, thin=cfg.thin_conv)
    return Generator(
        in_width=cfg.in_width,
        enc_widths=tuple(cfg.enc_widths),
        n_res=cfg.n_res,
        dec_widths=tuple(cfg.dec_widths),
        T=cfg.T,
        unroll=(steps or cfg.T) if cfg.unroll is None else cfg.unroll,
        bn_momentum=cfg.bn_momentum,
        step_stats=cfg.step_stats,
        step_gru=cfg.step_gru,
        steps=steps,
        bn_grad=cfg.bn_grad,
        conv=cfg.g_conv,
        thin=cfg.thin_conv,
    )


def discriminator(cfg: ModelConfig) -> Discriminator:
    return Discriminator(
        branch_widths=tuple(cfg.d_branch_widths),
        trunk_widths=tuple(cfg.d_trunk_widths),
        bn_momentum=cfg.bn_momentum,
        bn_grad=cfg.bn_grad,
        conv=cfg.d_conv,
        thin=cfg.thin_conv,
    )


def optimizer(hp: Hyper) -> optax.GradientTransformation:
    """Each network's optimizer (Adam's moments; checkpoints rebuild its state with it)."""
    # lr is applied outside (``_apply``), so the state never holds it and it can be vmapped
    return optax.scale_by_adam(b1=hp.b1, b2=hp.b2, eps=hp.eps)


def param_count(tree) -> int:
    return sum(int(x.size) for x in jax.tree.leaves(tree))


def init_state(key: jax.Array, config: ModelConfig, hyper: Hyper | None = None) -> TrainState:
    """Fresh params, statistics and optimizer states for ``config``; ``key`` seeds all of it.
    Jitted (``config`` static): an eager Flax init dispatches op by op, far slower. Called
    inside another trace (``jax.eval_shape``, an outer ``jit``) it is traced into that
    program, whose compiler options apply."""
    hyper = (hyper or Hyper()).as_arrays()
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((key, hyper))):
        return _init_state(key, config, hyper)
    return _init_state_jit(key, config, hyper)


# Compiled without LLVM's optimisations: the program runs once, and it is mostly the random
# draws of every parameter, kernels the optimiser spends far longer on than they take to run
# (docs/model.md, "Initialisation"). The values are those of an optimised compile up to the
# rounding of the truncated-normal draws (a few ulp in some kernels).
@functools.partial(jax.jit, static_argnums=1,
                   compiler_options={"xla_backend_optimization_level": 0})
def _init_state_jit(key, config, hyper):
    return _init_state(key, config, hyper)


def _init_state(key: jax.Array, config: ModelConfig, hyper: Hyper) -> TrainState:
    k_g, k_d1, k_d2, k_state = jax.random.split(key, 4)
    s = config.size
    m = jnp.zeros((2, s, s, 1))
    q = jnp.zeros((2, s, s, 2))
    h = jnp.zeros((2, s, s, 1))
    gv = generator(config).init(k_g, q, m, h, train=False)
    D = discriminator(config)
    d1v = D.init(k_d1, h, m, train=False)
    d2v = D.init(k_d2, h, q, train=False)
    opt = optimizer(hyper)
    return TrainState(
        g_params=gv["params"],
        g_stats=gv["batch_stats"],
        d1_params=d1v["params"],
        d1_stats=d1v["batch_stats"],
        d2_params=d2v["params"],
        d2_stats=d2v["batch_stats"],
        g_opt=opt.init(gv["params"]),
        d1_opt=opt.init(d1v["params"]),
        d2_opt=opt.init(d2v["params"]),
        step=jnp.zeros((), jnp.int32),
        key=k_state,
        hyper=hyper,
        config=config,
    )


def init_sweep(key: jax.Array, config: ModelConfig, hypers: Hyper) -> TrainState:
    """A stacked state for a stacked ``hypers`` ([K] leaves): member k is exactly
    ``init_state(jax.random.split(key, K)[k], config, hypers[k])`` (K calls of the one
    compiled init, stacked: cheaper to compile than a vmapped init)."""
    hypers = hypers.as_arrays()
    K = jax.tree.leaves(hypers)[0].shape[0]
    keys = jax.random.split(key, K)
    members = [
        init_state(keys[k], config, jax.tree.map(lambda x, k=k: x[k], hypers)) for k in range(K)
    ]
    return jax.tree.map(lambda *x: jnp.stack(x), *members)


def _apply(params, grads, opt_state, hp: Hyper, lr):
    updates, opt_state = optimizer(hp).update(grads, opt_state, params)
    params = jax.tree.map(lambda p, u: p - lr * u, params, updates)
    return params, opt_state


def train_step(state: TrainState, batch: dict, key: jax.Array | None = None
               ) -> tuple[TrainState, dict]:
    """One alternating GAN step (D1 and D2, then G) on ``batch`` (``map [B,s,s,1]``, ``state
    [B,s,s,2]``, ``heuristic [B,s,s,1]``, float32 in [0, 1]). Pure; returns the new state and
    a dict of scalar metrics (plus per-step ``[T]`` arrays ``h_mean``, ``d1_fake_t``,
    ``d2_fake_t``). The noise comes from ``key`` when given (the state's key is then left as
    it is), else from the state's own key, which the step advances: the default, so a
    checkpoint carries where its random sequence stands. A config without discriminators
    (``adversarial=False``) skips their update and G's adversarial term (their metrics read
    0); ``path_iters > 0`` adds ``path_weight`` times the path term (``losses.path_cost``)."""
    cfg, hp = state.config, state.hyper
    T = cfg.T
    m, q, real = batch["map"], batch["state"], batch["heuristic"]
    B, s = m.shape[0], m.shape[1]
    if key is None:
        key, k_z = jax.random.split(state.key)
    else:
        key, k_z = state.key, key
    z = sample_noise(k_z, (B, s, s, 1), cfg.noise)
    G, D = generator(cfg), discriminator(cfg)

    # 1. the generator's T steps, train mode, kept as a VJP
    def gen_fwd(gp):
        out, upd = G.apply(
            {"params": gp, "batch_stats": state.g_stats},
            q,
            m,
            z,
            train=True,
            mutable=["batch_stats"],
        )
        return out, upd["batch_stats"]

    (h, logits), g_vjp, g_stats = jax.vjp(gen_fwd, state.g_params, has_aux=True)

    # 2. the discriminators on [real; h_1; ...; h_T], one call each (arms without them skip it)
    def d_loss(dp, stats, cond):  # cond [B]: every group's (models/discriminator.py)
        fake = jax.lax.stop_gradient(h).reshape((T * B, s, s, 1))
        lg, upd = D.apply(
            {"params": dp, "batch_stats": stats},
            jnp.concatenate([real, fake], axis=0),
            cond,
            groups=T + 1,
            train=True,
            mutable=["batch_stats"],
        )
        real_l, fake_l = lg[:B], lg[B:].reshape(T, B)
        loss = losses.discriminator_loss(real_l, fake_l, hp.real_target)
        return loss, (upd["batch_stats"], real_l, fake_l)

    d1_params, d1_stats, d1_opt = state.d1_params, state.d1_stats, state.d1_opt
    d2_params, d2_stats, d2_opt = state.d2_params, state.d2_stats, state.d2_opt
    if cfg.adversarial:
        d_grad = jax.value_and_grad(d_loss, has_aux=True)
        (d1_l, (d1_stats, d1_real, d1_fake)), g1 = d_grad(d1_params, d1_stats, m)
        (d2_l, (d2_stats, d2_real, d2_fake)), g2 = d_grad(d2_params, d2_stats, q)
        d1_params, d1_opt = _apply(d1_params, g1, d1_opt, hp, hp.lr_d1)
        d2_params, d2_opt = _apply(d2_params, g2, d2_opt, hp, hp.lr_d2)
        d1_params = losses.clip_params(d1_params, hp.clip)
        d2_params = losses.clip_params(d2_params, hp.clip)

    # 3. the generator against the updated discriminators, and its supervised terms
    def g_loss(h, logits):
        hf = h.reshape((T * B, s, s, 1))

        def score(dp, stats, cond):
            lg, _ = D.apply(
                {"params": dp, "batch_stats": stats},
                hf,
                cond,
                groups=T,
                train=True,
                mutable=["batch_stats"],
            )
            return lg.reshape(T, B)

        adv = jnp.zeros((), jnp.float32)
        if cfg.adversarial:
            l1, l2 = score(d1_params, d1_stats, m), score(d2_params, d2_stats, q)
            adv = losses.generator_adv_loss(l1, l2, cfg.saturating, hp.d1_weight, hp.d2_weight)
        pix = losses.pixel_loss(logits, real)
        path = jnp.zeros((), jnp.float32)
        if cfg.path_iters:  # per problem over the side, so its scale does not grow with s
            path = losses.path_cost(h[-1, ..., 0], m[..., 0] > 0.5, q[..., 0] > 0.5,
                                    q[..., 1] > 0.5, cfg.path_iters).mean() / s
        total = hp.adv_weight * adv + hp.pixel_weight * pix + hp.path_weight * path
        return total, (adv, pix, path)

    (g_l, (g_adv, pix, path)), cot = jax.value_and_grad(g_loss, argnums=(0, 1), has_aux=True)(
        h, logits)
    (gg,) = g_vjp(cot)
    g_params, g_opt = _apply(state.g_params, gg, state.g_opt, hp, hp.lr_g)

    new = state.replace(
        g_params=g_params,
        g_stats=g_stats,
        d1_params=d1_params,
        d1_stats=d1_stats,
        d2_params=d2_params,
        d2_stats=d2_stats,
        g_opt=g_opt,
        d1_opt=d1_opt,
        d2_opt=d2_opt,
        step=state.step + 1,
        key=key,
    )
    sig = jax.nn.sigmoid
    if not cfg.adversarial:  # no discriminator ran: its entries are zeros (logs keep one form)
        d1_l = d2_l = g1 = g2 = jnp.zeros((), jnp.float32)
        d1_real = d2_real = jnp.full((B,), -jnp.inf, jnp.float32)  # sigmoid: 0
        d1_fake = d2_fake = jnp.full((T, B), -jnp.inf, jnp.float32)
    metrics = dict(
        g_loss=g_l,
        g_adv=g_adv,
        pixel=pix,
        path=path,
        d1_loss=d1_l,
        d2_loss=d2_l,
        d1_real=sig(d1_real).mean(),
        d1_fake=sig(d1_fake).mean(),
        d2_real=sig(d2_real).mean(),
        d2_fake=sig(d2_fake).mean(),
        d1_fake_t=sig(d1_fake).mean(axis=1),
        d2_fake_t=sig(d2_fake).mean(axis=1),
        h_mean=h.mean(axis=(1, 2, 3, 4)),
        g_grad_norm=optax.tree.norm(gg),
        d1_grad_norm=optax.tree.norm(g1),
        d2_grad_norm=optax.tree.norm(g2),
    )
    return new, metrics


def astype(tree, dtype):
    """``tree`` (a ``TrainState``, a batch, a ``Hyper``) with every floating-point leaf cast to
    ``dtype``; PRNG keys, step counts and the config are left as they are.

    For numerical checks: ``train_step`` on a float64 state and batch computes the same maths
    in float64, where summation order shows near 1e-15 instead of float32's 1e-7 amplified by
    the gradient's cancellations and Adam's normalised step (docs/model.md, "Equivalence
    tests"). float64 needs ``jax_enable_x64`` (``with jax.enable_x64(True): ...``)."""
    dtype = jnp.dtype(dtype)
    if dtype.itemsize == 8 and not jax.config.jax_enable_x64:
        raise ValueError(f"astype(..., {dtype.name}): 64-bit types need jax_enable_x64 "
                         "(wrap the call in `with jax.enable_x64(True):`); without it JAX "
                         "would silently give float32")

    def one(x):
        return x.astype(dtype) if jnp.issubdtype(jnp.result_type(x), jnp.floating) else x

    return jax.tree.map(one, tree)


# The losses and gradient norms a guarded step checks, in the order ``metrics["finite"]`` has.
GUARDED = ("g_loss", "d1_loss", "d2_loss", "g_grad_norm", "d1_grad_norm", "d2_grad_norm")


def guarded_train_step(state: TrainState, batch: dict) -> tuple[TrainState, dict]:
    """``train_step`` that keeps the input state when a loss or a gradient norm is not finite.

    ``metrics["finite"]`` is a bool ``[len(GUARDED)]``; when any is False the returned state
    is the input state, bit for bit, so the caller can still save it after the input buffers
    were donated (the training loop stops there, naming the step and the loss)."""
    new, m = train_step(state, batch)
    finite = jnp.stack([jnp.isfinite(m[k]) for k in GUARDED])
    ok = finite.all()
    new = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, state)
    return new, {**m, "finite": finite}


# XLA options for the model's compiled programs: the training steps and ``generate_jit``.
# XLA:CPU's YNNPACK fusions off: its own convolution and loop kernels ran them faster on the
# 2-core CPU (YNNPACK's ran G's inference on one core), and float32 sums in them round
# differently (docs/model.md, "XLA options"; experiments/model_bench/step_variants.py). An
# ``xla_cpu_*`` option is read by the CPU compiler alone. A jit with compiler options cannot be
# nested in another jit, so the functions a caller may jit again (``train_step``,
# ``generate``) stay plain and their ``*_jit`` twins carry the options.
STEP_COMPILER_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}


def step_compiler_options() -> dict:
    """A copy of ``STEP_COMPILER_OPTIONS``, for a step compiled elsewhere (``distributed``)."""
    return dict(STEP_COMPILER_OPTIONS)


train_step_jit = jax.jit(train_step, donate_argnums=0, compiler_options=STEP_COMPILER_OPTIONS)
guarded_step_jit = jax.jit(guarded_train_step, donate_argnums=0,
                           compiler_options=STEP_COMPILER_OPTIONS)


# A sweep's members stepped together, as one vmapped program.
sweep_step_vmap = jax.jit(jax.vmap(train_step, in_axes=(0, None)), donate_argnums=0,
                          compiler_options=STEP_COMPILER_OPTIONS)


@functools.partial(jax.jit, static_argnums=1)
def _unstack(state: TrainState, K: int) -> list[TrainState]:
    return [jax.tree.map(lambda x, k=k: x[k], state) for k in range(K)]


@jax.jit
def _stack(trees: list):
    return jax.tree.map(lambda *x: jnp.stack(x), *trees)


SWEEP_STRATEGIES = ("vmap", "members")


def sweep_strategy(backend: str | None = None) -> str:
    """The faster way to step a sweep on ``backend`` (default: JAX's default backend).

    On a CPU the vmapped program runs at a fraction of K separate steps, and one member after
    another inside one program (``lax.map``, or the members unrolled) is no faster than K
    separate steps, so ``"members"`` is K separate steps of ``train_step_jit``'s program, run
    side by side on threads (experiments/results/model_bench.md). On an accelerator one small
    model leaves the chip idle, which is what the vmap is for."""
    return "members" if (backend or jax.default_backend()) == "cpu" else "vmap"


def sweep_workers(K: int) -> int:
    """How many members the ``"members"`` strategy steps at once: one a core, at most K. Each
    step in flight holds its own temporary buffers, and more threads than cores measured no
    faster on ``small`` (docs/model.md, "Sweeps")."""
    return max(1, min(K, len(os.sched_getaffinity(0))))


def _threads_trace_as_the_caller() -> bool:
    """Whether a fresh thread would trace ``train_step_jit`` as this one does. JAX keeps
    context managers' settings (``jax.enable_x64``, ``jax.default_device``, ...) per thread,
    so under one a worker thread would trace another program (without ``enable_x64``, one that
    fails on float64 inputs): the members then run in the caller's thread. The comparison
    reads JAX's trace context, the key of its compilation cache (a private module, so: no
    threads where it is missing)."""
    try:
        from jax._src.config import trace_context
    except ImportError:
        return False
    with ThreadPoolExecutor(1) as pool:
        return pool.submit(trace_context).result() == trace_context()


def sweep_step(state: TrainState, batch: dict, strategy: str | None = None,
               workers: int | None = None) -> tuple[TrainState, dict]:
    """One ``train_step`` for every member of a stacked sweep state (``init_sweep``) on the
    same batch; metrics with a leading ``[K]`` axis. The state is consumed (its buffers are
    reused; do not read it afterwards). ``strategy``: ``"vmap"`` (one vmapped program) or
    ``"members"`` (the members taken apart, ``train_step_jit`` on each, ``workers`` of them
    at a time on threads, stacked again); None picks ``sweep_strategy()``. ``workers``
    (``"members"`` only; default ``sweep_workers(K)``): 1 steps them one after another in this
    thread, as it does whenever a thread-local JAX setting is in force here. Every way gives
    every member's ``train_step``; the member strategy runs the very program a single step
    runs, so its members are that step's bit for bit (tested)."""
    strategy = strategy or sweep_strategy()
    if strategy not in SWEEP_STRATEGIES:
        raise ValueError(f"sweep_step: strategy={strategy!r}; expected one of "
                         f"{SWEEP_STRATEGIES} or None")
    if workers is not None and (strategy != "members" or int(workers) < 1):
        raise ValueError(f"sweep_step: workers={workers!r}; it is a count of 1 or more, and "
                         f'only the "members" strategy takes one (strategy={strategy!r})')
    if strategy == "vmap":
        return sweep_step_vmap(state, batch)
    K = int(jax.tree.leaves(state.g_params)[0].shape[0])
    members = _take_members(state, K)
    n = sweep_workers(K) if workers is None else min(int(workers), K)
    if n == 1 or not _threads_trace_as_the_caller():
        out = [train_step_jit(one, batch) for one in members]
    else:
        def step(one):  # waits for its member, so each thread runs one step at a time
            return jax.block_until_ready(train_step_jit(one, batch))

        with ThreadPoolExecutor(n) as pool:
            out = list(pool.map(step, members))
    new, metrics = _stack(out)
    _keep_members(new, [st for st, _ in out])
    return new, metrics


# The members each stacked state that ``sweep_step`` returned was stacked from, while that
# state lives: the next step takes them instead of copying them out again (K x leaves copies,
# each an XLA:CPU thunk of its own), so a sweep holds its state twice. Keyed by id, checked by
# a weak reference; an entry is taken once, since the step donates the members' buffers.
_MEMBERS: dict[int, tuple[weakref.ref, list]] = {}


def _keep_members(stacked: TrainState, members: list) -> None:
    key = id(stacked)
    _MEMBERS[key] = (weakref.ref(stacked), members)
    weakref.finalize(stacked, _MEMBERS.pop, key, None)


def _take_members(stacked: TrainState, K: int) -> list:
    ref, members = _MEMBERS.pop(id(stacked), (None, None))
    if ref is not None and ref() is stacked and len(members) == K:
        return members
    return _unstack(stacked, K)


@jax.jit
def recompute_stats(state: TrainState, batches: dict, key: jax.Array) -> TrainState:
    """``state`` with G's BatchNorm running averages re-estimated at its current params: per
    step, the mean over K batches (``batches``: the train step's dict with a leading [K] axis)
    of that step's batch mean and variance. The running averages of training lag behind
    params that move every step; these describe the params as they are. Needs per-step
    statistics (``ModelConfig.step_stats``): shared ones would hold the last step's only."""
    if not state.config.step_stats:
        raise ValueError("recompute_stats: the model shares one set of BatchNorm statistics "
                         "across steps (ModelConfig.step_stats=False); nothing per step to fill")
    cfg = dataclasses.replace(state.config, bn_momentum=0.0)  # the update = the batch's stats
    G = generator(cfg)
    K = batches["map"].shape[0]

    def one(args):
        b, k = args
        z = sample_noise(k, b["map"].shape[:3] + (1,), cfg.noise)
        _, upd = G.apply({"params": state.g_params, "batch_stats": state.g_stats}, b["state"],
                         b["map"], z, train=True, mutable=["batch_stats"])
        return upd["batch_stats"]

    stats = jax.lax.map(one, (batches, jax.random.split(key, K)))
    return state.replace(g_stats=jax.tree.map(lambda x: x.mean(0), stats))


@functools.partial(jax.jit, static_argnames="steps")
def generate(state: TrainState, map_m, state_q, key, steps: int | None = None):
    """The generator's outputs ``h [steps, B, s, s, 1]`` for a batch (``steps`` None: the
    config's ``infer_steps``), eval-mode BatchNorm (running statistics). Jitted (one compile
    per config, batch shape and steps) and nestable in a caller's jit; ``generate_jit`` (what
    ``rgm_jax.generate`` and ``infer.predict`` call) is the same with the step's compiler
    options, faster on a CPU, for top-level calls."""
    cfg = state.config
    z = sample_noise(key, map_m.shape[:3] + (1,), cfg.noise)
    h, _ = generator(cfg, steps or cfg.infer_steps).apply(
        {"params": state.g_params, "batch_stats": state.g_stats}, state_q, map_m, z, train=False
    )
    return h


generate_jit = jax.jit(generate.__wrapped__, static_argnames="steps",
                       compiler_options=STEP_COMPILER_OPTIONS)
