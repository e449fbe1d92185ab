"""The train state and one pure, jit-compiled GAN train step.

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

import jax
import jax.numpy as jnp
import optax
from flax import struct

from rgm_jax.models import Discriminator, Generator, sample_noise
from rgm_jax.models.unet import UNet
from rgm_jax.train import losses
from rgm_jax.train.config import PRESETS, Hyper, ModelConfig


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
