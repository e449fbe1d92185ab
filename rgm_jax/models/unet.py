"""A U-Net heuristic generator: one pass, skip connections, no recurrence, no noise.

The supervised baseline of the model study (docs/model.md, "The model study", arm D): what a
standard image-to-image network trained with a pixel loss draws, beside the recurrent
generator. It takes the generator's arguments and returns its outputs, with a steps axis of
one, so ``train.train_step``, ``train.generate`` and the evaluation take it unchanged.

Levels at s, s/2, s/4 (``widths``, one per level): at each, two CBRs; down by a stride-2 CBR;
``n_mid`` residual blocks at the bottom; up by (nearest x2 + CBR), concatenated with the
level's skip, two CBRs; a 3x3 conv to one logit. The state q and the map m are concatenated
as the input (two + one channels); z is accepted and ignored, since a supervised network
trained on one target has no use for noise (the Neural RRT* recipe has none).
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax.numpy as jnp

from rgm_jax.models.generator import CBR, ResBlock
from rgm_jax.models.thin_conv import ThinConv


class UNet(nn.Module):
    """``__call__(state_q [B,s,s,2], map_m [B,s,s,1], z, train)`` -> ``(h, logits)``, both
    ``[1, B, s, s, 1]``; ``s`` divisible by ``2 ** (len(widths) - 1)``."""

    widths: Sequence[int] = (16, 32, 64)
    n_mid: int = 1
    bn_momentum: float = 0.9
    bn_grad: str = "analytic"
    conv: str = "phases"
    thin: str = "taps"

    @nn.compact
    def __call__(self, state_q, map_m, z, train: bool = True):
        del z
        n = len(self.widths)
        B, H, W, _ = map_m.shape
        if H % 2 ** (n - 1) or W % 2 ** (n - 1):
            raise ValueError(f"UNet: input {H} x {W} does not halve {n - 1} times")
        kw = dict(bn_momentum=self.bn_momentum, bn_grad=self.bn_grad)
        x = jnp.concatenate([state_q, map_m.astype(state_q.dtype)], axis=-1)
        skips = []
        for j, w in enumerate(self.widths):
            if j:
                x = CBR(w, stride=2, conv=self.conv, name=f"down_{j}", **kw)(x, train)
            else:
                x = CBR(w, thin=self.thin, name="in", **kw)(x, train)
            x = CBR(w, name=f"enc_{j}", **kw)(x, train)
            skips.append(x)
        for j in range(self.n_mid):
            x = ResBlock(self.widths[-1], name=f"mid_{j}", **kw)(x, train)
        for j in range(n - 2, -1, -1):
            w = self.widths[j]
            x = CBR(w, upsample=True, conv=self.conv, name=f"up_{j}", **kw)(x, train)
            x = jnp.concatenate([x, skips[j]], axis=-1)
            x = CBR(w, name=f"dec_{j}a", **kw)(x, train)
            x = CBR(w, name=f"dec_{j}b", **kw)(x, train)
        if self.thin == "taps":
            logit = ThinConv(1, 3, name="out")(x)
        else:
            logit = nn.Conv(1, (3, 3), padding="SAME", name="out")(x)
        return nn.sigmoid(logit)[None], logit[None]
