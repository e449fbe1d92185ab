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
    y: jax.Array  # [N] f32  scans over an [N, 2] layout are slower on XLA:CPU (docs/planner.md)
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


def _flat_vmap_rule(fn, n_node_args):
    """A vmap rule that runs ``fn`` once over the B problems laid end to end.

    vmap of a gather builds [B, N, 2] index tuples (~40 % of an RRT* iteration here); one flat
    gather over B * N nodes, parents offset by b * N, does the same work without them. The
    first argument is ``parent``; the first ``n_node_args`` are per node; the rest are flags
    per problem (or per node, after an inner flattening). Nested vmaps (seeds x problems)
    flatten again through the same rule.
    """

    def rule(axis_size, in_batched, *args):
        B = axis_size
        args = [x if b else jnp.broadcast_to(x, (B,) + jnp.shape(x))
                for x, b in zip(args, in_batched, strict=True)]
        shape = args[0].shape
        N = shape[-1]
        offset = (jnp.arange(B, dtype=args[0].dtype) * N)[:, None]
        flat = [(args[0] + offset).reshape(-1)] + [a.reshape(-1) for a in args[1:n_node_args]]
        for a in args[n_node_args:]:
            flat.append(jnp.broadcast_to(a[:, None] if a.ndim == 1 else a, shape).reshape(-1))
        flat.append(jnp.broadcast_to(offset, shape).reshape(-1))  # each node's root
        return fn(*flat).reshape(shape), True

    return rule


def _path_costs(parent_N, edge_N, run, root_N):
    N = parent_N.shape[0]
    max_rounds = max(1, math.ceil(math.log2(N)) + 1)

    def cond(c):
        _, nxt, k = c
        return jnp.any((nxt != root_N) & run) & (k < max_rounds)

    def body(c):
        acc, nxt, k = c
        return acc + acc[nxt], nxt[nxt], k + 1

    return jax.lax.while_loop(cond, body, (edge_N, parent_N, jnp.array(0, jnp.int32)))[0]


@jax.custom_batching.custom_vmap
def path_costs(parent_N: jax.Array, edge_N: jax.Array, run: jax.Array | bool = True) -> jax.Array:
    """Exact cost-to-root of every node by pointer doubling: ``cost[i] = sum of edges to root``.

    Node 0 is the root. After round k, ``acc[i]`` sums the 2^k edges above i and ``nxt[i]`` is
    the 2^k-th ancestor, so ceil(log2(depth + 1)) rounds suffice; the loop stops once every
    pointer reached the root, which keeps shallow trees cheap. The round cap only guards
    against a cycle. With ``run`` False no round is made (the result is then meaningless):
    under ``vmap`` the loop runs only as long as the deepest tree that needs it.
    """
    return _path_costs(parent_N, edge_N, run, 0)


path_costs.def_vmap(_flat_vmap_rule(_path_costs, 2))


def _relax_subtrees(parent_N, edge_N, cost_N, fresh_N, root_N):
    N = parent_N.shape[0]

    def cond(c):
        _, front, k = c
        return jnp.any(front) & (k < N)

    def body(c):
        cost, front, k = c
        below = front[parent_N] & (jnp.arange(N) != root_N)
        return jnp.where(below, cost[parent_N] + edge_N, cost), below, k + 1

    return jax.lax.while_loop(cond, body, (cost_N, fresh_N, jnp.array(0, jnp.int32)))[0]


@jax.custom_batching.custom_vmap
def relax_subtrees(parent_N: jax.Array, edge_N: jax.Array, cost_N: jax.Array,
                   fresh_N: jax.Array) -> jax.Array:
    """Push exact costs down from the ``fresh`` nodes (whose cost is already exact) to all
    their descendants, one tree level per round: ``height of the tallest fresh subtree`` rounds.
    """
    return _relax_subtrees(parent_N, edge_N, cost_N, fresh_N, 0)


relax_subtrees.def_vmap(_flat_vmap_rule(_relax_subtrees, 4))


def extract_path(tree: Tree, node: jax.Array, goal_2: jax.Array, found: jax.Array,
                 max_points: int | None = None):
    """The path root -> node -> goal as a padded ``[P, 2]`` array and its length L.

    ``P = max_points`` (default N + 1, always enough). A path longer than P keeps its first
    P points and still reports its true L, so ``L > P`` says it was cut. Padding repeats the
    goal, so a padded path still draws correctly. When ``found`` is False, L is 0.
    """
    N = tree.x.shape[0]
    P = N + 1 if max_points is None else max_points

    def up(i, _):
        return tree.parent[i], i

    _, chain = jax.lax.scan(up, node, None, length=N)  # node, parent(node), ..., root, root...
    depth = jnp.argmax(chain == 0)  # index of the root in the chain
    L = depth + 2  # nodes root..node plus the goal
    k = jnp.arange(P)
    src = jnp.clip(depth - k, 0, N - 1)
    pts = jnp.stack([tree.x[chain[src]], tree.y[chain[src]]], axis=-1)
    pts = jnp.where((k < L - 1)[:, None], pts, goal_2[None, :].astype(jnp.float32))
    return pts, jnp.where(found, L, 0).astype(jnp.int32)
