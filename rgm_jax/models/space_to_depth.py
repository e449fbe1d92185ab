"""The discriminators' 4 x 4 stride-2 convolution, computed as space-to-depth + a 2 x 2 one.

A 4 x 4 kernel at stride 2 with SAME padding (one cell each side, for even sizes) reads
every output cell's 2 x 2 block of 2 x 2 input blocks. Folding each 2 x 2 input block into
the channels (``x [N, H, W, C]`` padded, then ``[N, H/2 + 1, W/2 + 1, 4C]``) and the kernel
the same way (``[4, 4, C, D]`` -> ``[2, 2, 4C, D]``) turns it into a stride-1 2 x 2 VALID
convolution: the same sums over the same products, in another order. Why: the gradient with
respect to the input of a stride-2 convolution is, on XLA:CPU, an input-dilated convolution
that runs at a fraction of the rate of an ordinary one, and G's loss differentiates through
every discriminator layer to its input; the folded form's input gradient is an ordinary
convolution plus the inverse reshape (docs/model.md, "Stride-2 convolutions"). The
parameter is the 4 x 4 kernel, so checkpoints are the same either way.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax.linen.dtypes import promote_dtype

MODES = ("space_to_depth", "direct")

_DIMS = ("NHWC", "HWIO", "NHWC")


def conv4x4_s2(x_NxHxWxC, k_4x4xCxD):
    """``lax.conv_general_dilated(x, k, (2, 2), "SAME")`` for even H and W, folded."""
    N, H, W, C = x_NxHxWxC.shape
    if k_4x4xCxD.shape[:3] != (4, 4, C) or H % 2 or W % 2:
        raise ValueError(f"conv4x4_s2: x {x_NxHxWxC.shape}, kernel {k_4x4xCxD.shape}; expected "
                         "even H and W and a [4, 4, C, D] kernel")
    D = k_4x4xCxD.shape[-1]
    Hp, Wp = H // 2 + 1, W // 2 + 1
    xp = jnp.pad(x_NxHxWxC, ((0, 0), (1, 1), (1, 1), (0, 0)))
    # [N, Hp, 2 (row in block), Wp, 2 (column in block), C] -> blocks into channels
    xs = xp.reshape(N, Hp, 2, Wp, 2, C).transpose(0, 1, 3, 2, 4, 5).reshape(N, Hp, Wp, 4 * C)
    # kernel row 2a + i, column 2b + j -> position (a, b), channel block (i, j)
    ks = (k_4x4xCxD.reshape(2, 2, 2, 2, C, D).transpose(0, 2, 1, 3, 4, 5)
          .reshape(2, 2, 4 * C, D))
    return jax.lax.conv_general_dilated(xs, ks, (1, 1), "VALID", dimension_numbers=_DIMS)


class Conv4x4S2(nn.Module):
    """``nn.Conv(features, (4, 4), strides=2, padding="SAME", use_bias=False)`` with the same
    parameter (``kernel [4, 4, C, D]``, lecun normal) and the same function, computed by
    ``conv4x4_s2``."""

    features: int

    @nn.compact
    def __call__(self, x):
        k = self.param("kernel", nn.initializers.lecun_normal(),
                       (4, 4, x.shape[-1], self.features), jnp.float32)
        x, k = promote_dtype(x, k)
        return conv4x4_s2(x, k)
