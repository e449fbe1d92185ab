"""The RGM generator: encoder, ConvGRU 1, residual blocks, ConvGRU 2, decoder, over T steps.

Written in Flax **linen**: a model is a stateless description; its parameters and BatchNorm
statistics are explicit pytrees (``{"params": ..., "batch_stats": ...}``) passed to
``Generator.apply``. That makes a train step a pure function of arrays, which ``jax.jit``
compiles once and ``jax.vmap`` maps over a batch of hyperparameter settings directly.

One *horizontal pass* G_h (the paper's term) is ``HorizontalStep``:

- encoder: the state q [B,s,s,2], the map m [B,s,s,1] and the step input x [B,s,s,1] (the noise
  z at step 1, the previous output h_{i-1} after) each pass a conv-BatchNorm-ReLU (CBR); the
  three are concatenated and pass three more CBRs with strides 2, 2, 1, to (s/4, s/4, C);
- GRU 1: a convolutional GRU whose gates are 3x3 convs (stride 1, SAME padding = the paper's
  padding 1) and whose candidate activation is a CBR instead of tanh; its hidden state carries
  from step to step;
- ``n_res`` residual blocks (conv-BN-ReLU-conv-BN + skip, ReLU);
- GRU 2, same kind, its own carried hidden state;
- decoder: two (nearest-neighbour x2 resize + 3x3 CBR) stages back to s x s, then a 3x3 conv to
  one channel: the logit; the heuristic is its sigmoid, in [0, 1]. (Resize + conv instead of a
  stride-2 transposed conv: on XLA:CPU the transposed conv's gradient costs many times its
  forward; docs/status.md has the measurement.)

The stride-2 convs' input gradient and the resize-then-conv stages are computed by output phases
(``phase_conv.py``; ``ModelConfig.g_conv``), and the input CBRs' convs (one- and two-channel
inputs) and the output conv's input gradient tap by tap (``thin_conv.py``;
``ModelConfig.thin_conv``): the same functions as XLA's direct forms.

``Generator`` runs G_h T times as one ``lax.scan`` (``nn.scan``): the weights are shared across
steps (``variable_broadcast="params"``), except, with ``step_gru``, the GRU blocks', which hold
one row per step indexed by the scanned step index (``per_step.py``); the scan carry holds the
two GRU hidden states and the previous output. BatchNorm statistics are threaded through the
scan as a carried variable collection (``variable_carry="batch_stats"``): in train mode
(``apply(..., mutable=["batch_stats"])``) every step normalises with its own batch statistics
and updates the running averages in sequence, exactly as T successive calls of one PyTorch
module would; in eval mode the running averages are read and left unchanged. With ``step_stats``
every step keeps running averages of its own (step 1 sees noise, later steps see h: one average
over all steps fits none of them, and eval mode then lost to train mode). ``unroll`` is the
scan's unroll factor (on XLA:CPU the gradient of a rolled scan of convolutions is ~17x slower
than unrolled, so the presets unroll fully).
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from rgm_jax.models.per_step import StepBatchNorm, StepConv
from rgm_jax.models.phase_conv import MODES as PHASE_MODES
from rgm_jax.models.phase_conv import PhaseConv
from rgm_jax.models.thin_conv import MODES as THIN_MODES
from rgm_jax.models.thin_conv import ThinConv, thin


class CBR(nn.Module):
    """conv -> BatchNorm -> ReLU (``relu=False`` leaves the activation out).

    ``stat_steps`` / ``weight_steps`` > 0 give the BatchNorm statistics / the conv kernel and
    BatchNorm affine one row per recurrence step (``per_step.py``); with both 0 this is plain
    ``nn.Conv`` + ``nn.BatchNorm``, the layout of checkpoints made before those existed.
    ``bn_grad``: how ``StepBatchNorm``'s train mode is differentiated (``batch_norm.py``;
    ``nn.BatchNorm`` is JAX's derivative). ``upsample``: the input is first resized x2
    (nearest neighbour). ``conv``: how a 3x3 stride-2 conv on an even-sized input and a
    resize followed by a 3x3 conv are computed (``phase_conv.py``: ``"phases"``, or
    ``"direct"``, XLA's); ``thin``: how a conv from or to at most two channels is computed
    (``thin_conv.py``: ``"taps"``, or ``"direct"``); the same parameter and function either
    way."""

    features: int
    kernel: int = 3
    stride: int = 1
    relu: bool = True
    bn_momentum: float = 0.9
    stat_steps: int = 0
    weight_steps: int = 0
    bn_grad: str = "analytic"
    upsample: bool = False
    conv: str = "phases"
    thin: str = "taps"

    @nn.compact
    def __call__(self, x, train: bool, t=0):
        if self.conv not in PHASE_MODES:
            raise ValueError(f"CBR: conv={self.conv!r}; expected one of {PHASE_MODES}")
        if self.thin not in THIN_MODES:
            raise ValueError(f"CBR: thin={self.thin!r}; expected one of {THIN_MODES}")
        even = x.shape[1] % 2 == 0 and x.shape[2] % 2 == 0
        phases = (self.conv == "phases" and not self.weight_steps and self.kernel == 3
                  and ((self.upsample and self.stride == 1)
                       or (self.stride == 2 and even and not self.upsample)))
        if self.upsample and not phases:
            x = _upsample2(x)
        if phases:
            x = PhaseConv(self.features, self.stride, self.upsample, name="Conv_0")(x)
        elif (self.thin == "taps" and not self.weight_steps and not self.upsample
              and thin(x.shape[-1], self.features)):
            x = ThinConv(self.features, self.kernel, self.stride, use_bias=False,
                         name="Conv_0")(x)
        elif self.weight_steps:
            x = StepConv(self.features, self.kernel, self.stride, use_bias=False,
                         steps=self.weight_steps, name="Conv_0")(x, t)
        else:
            x = nn.Conv(
                self.features,
                (self.kernel, self.kernel),
                strides=(self.stride, self.stride),
                padding="SAME",
                use_bias=False,
            )(x)
        if self.stat_steps or self.weight_steps:
            x = StepBatchNorm(self.stat_steps, self.weight_steps, self.bn_momentum,
                              grad=self.bn_grad, name="BatchNorm_0")(x, t, train)
        else:  # flax's own, so that old checkpoints give the same outputs to the bit
            x = nn.BatchNorm(use_running_average=not train, momentum=self.bn_momentum)(x)
        return nn.relu(x) if self.relu else x


class ConvGRU(nn.Module):
    """Convolutional GRU: gates z, r = sigmoid(3x3 conv [x, h]); candidate = CBR([x, r * h]);
    h' = (1 - z) * h + z * candidate. Returns h' (also the block's output). ``weight_steps``
    > 0: gates and candidate have weights of their own at each step (the paper's figure)."""

    features: int
    bn_momentum: float = 0.9
    stat_steps: int = 0
    weight_steps: int = 0
    bn_grad: str = "analytic"

    @nn.compact
    def __call__(self, x, h, train: bool, t=0):
        xh = jnp.concatenate([x, h], axis=-1)
        if self.weight_steps:
            gates = StepConv(2 * self.features, steps=self.weight_steps, name="gates")(xh, t)
        else:
            gates = nn.Conv(2 * self.features, (3, 3), padding="SAME", name="gates")(xh)
        z, r = jnp.split(nn.sigmoid(gates), 2, axis=-1)
        cand = CBR(self.features, bn_momentum=self.bn_momentum, stat_steps=self.stat_steps,
                   weight_steps=self.weight_steps, bn_grad=self.bn_grad, name="candidate")(
            jnp.concatenate([x, r * h], axis=-1), train, t
        )
        return (1.0 - z) * h + z * cand


class ResBlock(nn.Module):
    features: int
    bn_momentum: float = 0.9
    stat_steps: int = 0
    bn_grad: str = "analytic"

    @nn.compact
    def __call__(self, x, train: bool, t=0):
        kw = dict(bn_momentum=self.bn_momentum, stat_steps=self.stat_steps, bn_grad=self.bn_grad)
        y = CBR(self.features, **kw)(x, train, t)
        y = CBR(self.features, relu=False, **kw)(y, train, t)
        return nn.relu(x + y)


def _upsample2(x):
    B, H, W, C = x.shape
    return jax.image.resize(x, (B, 2 * H, 2 * W, C), method="nearest")


class HorizontalStep(nn.Module):
    """One horizontal pass G_h as a scan body: carry (g1, g2, x), step index i -> carry',
    (h, logit). ``stat_steps`` / ``gru_steps``: rows of per-step statistics / GRU weights."""

    in_width: int
    enc_widths: Sequence[int]
    n_res: int
    dec_widths: Sequence[int]
    bn_momentum: float
    train: bool
    stat_steps: int = 0
    gru_steps: int = 0
    bn_grad: str = "analytic"
    conv: str = "phases"
    thin: str = "taps"

    @nn.compact
    def __call__(self, carry, state_q, map_m, i):
        g1, g2, x = carry
        kw = dict(bn_momentum=self.bn_momentum, stat_steps=self.stat_steps, bn_grad=self.bn_grad)
        rc = dict(kw, conv=self.conv)  # the convs that change resolution: CBR's ``conv``
        ic = dict(kw, thin=self.thin)  # the input CBRs: their inputs have 1 or 2 channels
        t = self.train
        f = jnp.concatenate(
            [
                CBR(self.in_width, name="enc_q", **ic)(state_q, t, i),
                CBR(self.in_width, name="enc_m", **ic)(map_m, t, i),
                CBR(self.in_width, name="enc_z", **ic)(x, t, i),
            ],
            axis=-1,
        )
        for j, (w, s) in enumerate(zip(self.enc_widths, (2, 2, 1), strict=True)):
            f = CBR(w, stride=s, name=f"enc_{j}", **rc)(f, t, i)
        gru = dict(kw, weight_steps=self.gru_steps)
        g1 = ConvGRU(self.enc_widths[-1], name="gru1", **gru)(f, g1, t, i)
        y = g1
        for j in range(self.n_res):
            y = ResBlock(self.enc_widths[-1], name=f"res_{j}", **kw)(y, t, i)
        g2 = ConvGRU(self.enc_widths[-1], name="gru2", **gru)(y, g2, t, i)
        y = g2
        for j, w in enumerate(self.dec_widths):
            y = CBR(w, upsample=True, name=f"dec_{j}", **rc)(y, t, i)
        if self.thin == "taps":  # to one channel: its input gradient by taps
            logit = ThinConv(1, 3, name="out")(y)
        else:
            logit = nn.Conv(1, (3, 3), padding="SAME", name="out")(y)
        h = nn.sigmoid(logit)
        return (g1, g2, h), (h, logit)


class Generator(nn.Module):
    """G(z | m, q): T recurrent horizontal passes.

    ``__call__(state_q [B,s,s,2], map_m [B,s,s,1], z [B,s,s,1], train)`` returns
    ``(h, logits)``, both ``[steps, B, s, s, 1]`` (channels last, like the dataset's heuristic);
    ``h = sigmoid(logits)`` in [0, 1]. Step 1 reads z, step i > 1 reads h_{i-1}.

    ``T`` is the number of steps the model is trained with and sizes its per-step rows:
    ``step_stats`` gives every step its own BatchNorm running averages, ``step_gru`` its own
    GRU weights (``per_step.py``). ``steps`` (None: T) is how many steps to run; a step past
    T reuses step T's rows (inference with T_infer > T).
    """

    in_width: int = 8
    enc_widths: Sequence[int] = (8, 8, 8)
    n_res: int = 1
    dec_widths: Sequence[int] = (8, 8)
    T: int = 2
    unroll: int = 1
    bn_momentum: float = 0.9
    step_stats: bool = False
    step_gru: bool = False
    steps: int | None = None
    bn_grad: str = "analytic"
    conv: str = "phases"
    thin: str = "taps"

    @nn.compact
    def __call__(self, state_q, map_m, z, train: bool = True):
        assert len(self.enc_widths) == 3 and len(self.dec_widths) == 2
        B, H, W, _ = map_m.shape
        assert H % 4 == 0 and W % 4 == 0, "the encoder downsamples by 4"
        C = self.enc_widths[-1]
        n = self.T if self.steps is None else self.steps
        hid = jnp.zeros((B, H // 4, W // 4, C), map_m.dtype)
        # The statistics are a scan carry only where they change: in a train-mode apply with
        # ``mutable=["batch_stats"]``. At init (a carry cannot create them; BatchNorm leaves
        # them alone at init) and in eval mode (read-only) they are broadcast like the params.
        carry_stats = self.is_mutable_collection("batch_stats") and not self.is_initializing()
        Step = nn.scan(
            HorizontalStep,
            variable_broadcast="params" if carry_stats else ["params", "batch_stats"],
            variable_carry="batch_stats" if carry_stats else False,
            split_rngs={"params": False},
            in_axes=(nn.broadcast, nn.broadcast, 0),
            length=n,
            unroll=min(self.unroll, n),
        )
        # A scan of length 1 is still a while loop in XLA (unrolled or not), whose gradient
        # XLA:CPU runs many times slower than straight-line code: one pass calls the scan's
        # module directly, the same function with the same variables.
        step = (HorizontalStep if n == 1 else Step)(
            self.in_width,
            tuple(self.enc_widths),
            self.n_res,
            tuple(self.dec_widths),
            self.bn_momentum,
            train,
            self.T if self.step_stats else 0,
            self.T if self.step_gru else 0,
            self.bn_grad,
            self.conv,
            self.thin,
            name="step",
        )
        carry = (hid, hid, z.astype(map_m.dtype))
        if n == 1:
            _, (h, logits) = step(carry, state_q, map_m, jnp.zeros((), jnp.int32))
            return h[None], logits[None]
        _, (h, logits) = step(carry, state_q, map_m, jnp.arange(n, dtype=jnp.int32))
        return h, logits


def sample_noise(key, shape, kind: str = "uniform"):
    """z ~ p_z of ``shape`` (e.g. [B, s, s, 1]): uniform on [0, 1) or standard normal.

    Always drawn as float32 (the generator casts it to the map's dtype), so a float64 run under
    ``jax_enable_x64`` sees the same noise as the float32 run it checks."""
    if kind == "uniform":
        return jax.random.uniform(key, shape, jnp.float32)
    if kind == "normal":
        return jax.random.normal(key, shape, jnp.float32)
    raise ValueError(f"noise kind {kind!r}: expected 'uniform' or 'normal'")
