"""The paper's losses, in log space from logits (D = sigmoid(logit)).

With l_i the discriminators' logits on the generator's output h_i (i = 1..T) and
w_i = (i - 1)^2 / T^2 (so w_1 = 0: the first step is free to explore):

- generator, the paper's (saturating, minimax) form, minimised:
  L(G) = sum_i w_i E[log(1 - D1(h_i|m)) + log(1 - D2(h_i|q))];
  the non-saturating option: L(G) = sum_i w_i E[-log D1(h_i|m) - log D2(h_i|q)];
- each discriminator, minimised (the paper maximises the negation; one-sided label
  smoothing: the real target is ``real_target``, 0.9 in the paper, the fake target stays 0):
  L(D) = BCE(D(real), real_target) + (1/T) sum_i BCE(D(h_i), 0);
- option (off in the paper): a supervised pixel BCE of every h_i against the ground truth,
  averaged over the T steps and the pixels, times ``pixel_weight``;
- option (the model study's arm E): ``path_cost``, the cost of the cheapest free chain of
  cells from start to goal through the last step's h, times ``path_weight``.

E[.] is the mean over the batch. ``log(1 - sigmoid(l)) = log_sigmoid(-l)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax


def step_weights(T: int) -> jax.Array:
    """w_i = (i - 1)^2 / T^2 for i = 1..T."""
    i = jnp.arange(1, T + 1, dtype=jnp.float32)
    return (i - 1.0) ** 2 / T**2


def bce(logits, target):
    """Mean binary cross-entropy of ``sigmoid(logits)`` against ``target`` (scalar or array)."""
    target = jnp.broadcast_to(jnp.asarray(target, logits.dtype), logits.shape)
    return jnp.mean(optax.sigmoid_binary_cross_entropy(logits, target))


def generator_adv_loss(fake1_TxB, fake2_TxB, saturating: bool = True, w1=1.0, w2=1.0):
    """The generator's adversarial loss from D1's and D2's logits on h_1..h_T, each [T, B];
    ``w1``, ``w2`` weight the two discriminators' terms (the paper: 1 and 1; 0 drops one)."""
    T = fake1_TxB.shape[0]
    if saturating:  # log(1 - D)
        t1, t2 = jax.nn.log_sigmoid(-fake1_TxB), jax.nn.log_sigmoid(-fake2_TxB)
    else:  # -log D
        t1, t2 = -jax.nn.log_sigmoid(fake1_TxB), -jax.nn.log_sigmoid(fake2_TxB)
    per_step = w1 * t1 + w2 * t2
    return jnp.sum(step_weights(T) * per_step.mean(axis=1))


def discriminator_loss(real_B, fake_TxB, real_target=0.9):
    """BCE(D(real), real_target) + (1/T) sum_i BCE(D(h_i), 0), from logits."""
    T = fake_TxB.shape[0]
    fake = sum(bce(fake_TxB[i], 0.0) for i in range(T)) / T
    return bce(real_B, real_target) + fake


def pixel_loss(logits_TxBxHxWx1, target_BxHxWx1):
    """Mean over steps and pixels of BCE(h_i, ground truth), from the generator's logits."""
    tgt = jnp.broadcast_to(target_BxHxWx1[None], logits_TxBxHxWx1.shape)
    return jnp.mean(optax.sigmoid_binary_cross_entropy(logits_TxBxHxWx1, tgt))


def clip_params(params, bound):
    """Weight clipping (WGAN): every leaf clamped to [-bound, bound]."""
    return jax.tree.map(lambda p: jnp.clip(p, -bound, bound), params)


# An obstacle cell's cost in ``path_cost``: more than any chain of free cells can cost (at most
# s * s cells of -log(floor) each), so the cheapest chain never crosses a wall while a free one
# exists within the relaxation's steps, and a cost past it means none does.
WALL_COST = 1e6


def path_cost(h_BxSxS, occ_BxSxS, start_BxSxS, goal_BxSxS, iters: int, floor: float = 0.02):
    """Per problem ``[B]``: the cost of the cheapest 4-connected chain of free cells from the
    start disk to the goal disk, a cell costing ``-log(floor + (1 - floor) h)``; 0 where no
    free chain of at most ``iters`` steps joins them (the problem then adds no gradient).

    The heuristic is what HRRT* samples: a chain of cells it marks likely is a tree that
    reaches the goal. The cheapest chain's cost is small only if h is high on a connected free
    route from start to goal, which a per-pixel loss does not weigh (a heuristic broken by one
    cell, or drawn across a wall, scores almost as well there). Its gradient (through the hard
    minima of ``iters`` Bellman-Ford rounds) raises h along the cheapest chain only; ``floor``
    bounds that gradient where h is near 0. Walls cost ``WALL_COST`` and carry no gradient.
    """
    h = h_BxSxS.astype(jnp.float32)
    free = ~occ_BxSxS.astype(bool)
    c = jnp.where(free, -jnp.log(floor + (1.0 - floor) * h), WALL_COST)
    big = jnp.asarray(jnp.inf, jnp.float32)
    d0 = jnp.where(start_BxSxS.astype(bool), c, big)

    def relax(d, _):
        pad = jnp.pad(d, ((0, 0), (1, 1), (1, 1)), constant_values=big)
        nb = jnp.minimum(jnp.minimum(pad[:, :-2, 1:-1], pad[:, 2:, 1:-1]),
                         jnp.minimum(pad[:, 1:-1, :-2], pad[:, 1:-1, 2:]))
        return jnp.minimum(d, nb + c), None

    d, _ = jax.lax.scan(relax, d0, None, length=iters)
    at_goal = jnp.min(jnp.where(goal_BxSxS.astype(bool), d, big), axis=(1, 2))
    return jnp.where(at_goal < WALL_COST, at_goal, 0.0)
