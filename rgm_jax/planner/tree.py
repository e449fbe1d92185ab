"""A search tree in fixed-size buffers, and the two whole-tree operations on it.

Node 0 is the root (the start). Slots ``>= n`` are unused: their parent is 0 and their edge 0,
so whole-buffer operations need no masks to stay well defined.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Tree:
    x: jax.Array  # [N] f32, node positions; x and y apart because whole-buffer distance
    y: jax.Array  # [N] f32  scans over an [N, 2] layout run ~10x slower on XLA:CPU
    parent: jax.Array  # [N] i32, parent index; the root is its own parent
    edge: jax.Array  # [N] f32, |pos[i] - pos[parent[i]]|
    cost: jax.Array  # [N] f32, path length from the root: cost[i] = cost[parent[i]] + edge[i]
    goal_dist: jax.Array  # [N] f32, |pos - goal| where the node connects to the goal, else inf
    n: jax.Array  # [] i32, used slots

    @property
    def pos(self) -> jax.Array:
        """Node positions ``[..., N, 2]``."""
        return jnp.stack([self.x, self.y], axis=-1)

    @property
    def goal_ok(self) -> jax.Array:
        """Nodes that connect to the goal ``[..., N]``."""
        return jnp.isfinite(self.goal_dist)


def empty_tree(start_2: jax.Array, max_nodes: int) -> Tree:
    N = max_nodes
    return Tree(
        x=jnp.zeros((N,), jnp.float32).at[0].set(start_2[0].astype(jnp.float32)),
        y=jnp.zeros((N,), jnp.float32).at[0].set(start_2[1].astype(jnp.float32)),
        parent=jnp.zeros((N,), jnp.int32),
        edge=jnp.zeros((N,), jnp.float32),
        cost=jnp.zeros((N,), jnp.float32),
        goal_dist=jnp.full((N,), jnp.inf, jnp.float32),
        n=jnp.array(1, jnp.int32),
    )


def path_costs(parent_N: jax.Array, edge_N: jax.Array, run: jax.Array | bool = True) -> jax.Array:
    """Exact cost-to-root of every node by pointer doubling: ``cost[i] = sum of edges to root``.

    After round k, ``acc[i]`` sums the 2^k edges above i and ``nxt[i]`` is the 2^k-th ancestor, so
    ceil(log2(depth + 1)) rounds suffice; the loop stops as soon as every pointer reached the
    root, which keeps shallow trees cheap. The round cap only guards against a cycle. With
    ``run`` False no round is made (the result is then meaningless): under ``vmap`` this lets the
    loop run only as long as the deepest tree that needs it, where a ``cond`` would run both ways.
    """
    N = parent_N.shape[0]
    max_rounds = max(1, math.ceil(math.log2(N)) + 1)

    def cond(c):
        _, nxt, k = c
        return jnp.any(nxt != 0) & (k < max_rounds) & run

    def body(c):
        acc, nxt, k = c
        return acc + acc[nxt], nxt[nxt], k + 1

    acc, _, _ = jax.lax.while_loop(cond, body, (edge_N, parent_N, jnp.array(0, jnp.int32)))
    return acc


def extract_path(tree: Tree, node: jax.Array, goal_2: jax.Array, found: jax.Array):
    """The path root -> node -> goal as a padded ``[N + 1, 2]`` array and its length.

    Padding repeats the last point (the goal), so a padded path still draws correctly. When
    ``found`` is False the length is 0.
    """
    N = tree.x.shape[0]

    def up(i, _):
        return tree.parent[i], i

    _, chain = jax.lax.scan(up, node, None, length=N)  # node, parent(node), ..., root, root...
    depth = jnp.argmax(chain == 0)  # index of the root in the chain
    L = depth + 2  # nodes root..node plus the goal
    k = jnp.arange(N + 1)
    src = jnp.clip(depth - k, 0, N - 1)
    pts = jnp.stack([tree.x[chain[src]], tree.y[chain[src]]], axis=-1)
    pts = jnp.where((k < L - 1)[:, None], pts, goal_2[None, :].astype(jnp.float32))
    return pts, jnp.where(found, L, 0).astype(jnp.int32)
