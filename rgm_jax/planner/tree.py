"""A search tree in fixed-size buffers, and the two whole-tree operations on it.

Node 0 is the root (the start). Slots ``>= n`` are unused: their parent is 0 and their edge 0,
so whole-buffer operations need no masks to stay well defined.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

# The cost of no path. One array for rrt, query and star: every distinct constant array is an
# operand of its own in the compiled loop, so two would change the program.
INF = jnp.float32(jnp.inf)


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


def _prefixes(N: int) -> tuple[int, ...]:
    """Buffer prefixes the cost update and the fallback scans may work on: ``N``, then every
    power of two below it down to 256 slots. Any ``N`` (callers size buffers ``iterations + 1``,
    which is odd), so a run's early iterations work on a short prefix whatever its buffer."""
    sizes = [N]
    p = 1 << max(N - 1, 1).bit_length()  # the smallest power of two >= N
    while p // 2 >= 256:
        p //= 2
        if p < N:
            sizes.append(p)
    return tuple(sizes)


def on_used(n: jax.Array, N: int, fn):
    """``fn(S)`` for the shortest prefix ``S`` of an ``N``-slot buffer that holds the ``n`` used
    slots (a real branch only where ``n`` is not batched)."""
    sizes = _prefixes(N)
    k = jnp.sum(jnp.asarray(sizes[1:]) >= n).astype(jnp.int32)
    return jax.lax.switch(k, [lambda S=S: fn(S) for S in sizes])


def _on_prefix(fn, parent_BxN, edge_BxN, run_B, n_B):
    """``fn`` (a flat doubling over B problems laid end to end) on the shortest prefix of the
    buffers that holds every running problem's used slots; the slots past it stay 0, which is
    what they are as unused slots (edge 0, parent the root)."""
    B, N = parent_BxN.shape
    sizes = _prefixes(N)
    need = jnp.max(jnp.where(run_B, n_B, 1))
    k = jnp.sum(jnp.asarray(sizes[1:]) >= need).astype(jnp.int32)  # smallest size >= need

    def on(S):
        def f():
            off = (jnp.arange(B, dtype=parent_BxN.dtype) * S)[:, None]
            flat = fn((parent_BxN[:, :S] + off).reshape(-1), edge_BxN[:, :S].reshape(-1),
                      jnp.broadcast_to(run_B[:, None], (B, S)).reshape(-1),
                      jnp.broadcast_to(off, (B, S)).reshape(-1))
            return jnp.pad(flat.reshape(B, S), ((0, 0), (0, N - S)))
        return f

    return jax.lax.switch(k, [on(S) for S in sizes])


@jax.custom_batching.custom_vmap
def _path_costs_used(parent_N, edge_N, run, n):
    return _on_prefix(_path_costs, parent_N[None], edge_N[None], jnp.asarray(run)[None],
                      jnp.asarray(n)[None])[0]


@_path_costs_used.def_vmap
def _path_costs_rule(axis_size, in_batched, parent, edge, run, n):
    B = axis_size
    parent, edge, run, n = [x if b else jnp.broadcast_to(x, (B,) + jnp.shape(x))
                            for x, b in zip((parent, edge, run, n), in_batched, strict=True)]
    if parent.ndim != 2:  # nested vmaps: every problem of every level, end to end
        return _path_costs_used(parent.reshape(-1, parent.shape[-1]),
                                edge.reshape(-1, edge.shape[-1]), run.reshape(-1),
                                n.reshape(-1)).reshape(parent.shape), True
    return _on_prefix(_path_costs, parent, edge, run, n), True


def path_costs(parent_N: jax.Array, edge_N: jax.Array, run: jax.Array | bool = True,
               n: jax.Array | int | None = None) -> jax.Array:
    """Exact cost-to-root of every node by pointer doubling: ``cost[i] = sum of edges to root``.

    Node 0 is the root. After round k, ``acc[i]`` sums the 2^k edges above i and ``nxt[i]`` is
    the 2^k-th ancestor, so ceil(log2(depth + 1)) rounds suffice; the loop stops once every
    pointer reached the root, which keeps shallow trees cheap. The round cap only guards
    against a cycle. With ``run`` False no round is made (the result is then meaningless):
    under ``vmap`` the loop runs only as long as the deepest tree that needs it. ``n``, the used
    slots, lets the work skip the unused end of the buffer (its costs come back 0); under
    ``vmap`` the prefix is the longest running problem's.
    """
    N = parent_N.shape[-1]
    n = jnp.asarray(N if n is None else n, jnp.int32)
    return _path_costs_used(parent_N, edge_N, jnp.asarray(run), n)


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
    Two walks up from ``node`` (its depth, then the points), so the cost follows the path's
    length, not the buffer's.
    """
    N = tree.x.shape[0]
    P = N + 1 if max_points is None else max_points

    def depth_of(c):
        i, d = c
        return tree.parent[i], d + 1

    depth = jax.lax.while_loop(lambda c: (c[0] != 0) & (c[1] < N), depth_of, (node, 0))[1]

    def put(c):  # the k-th ancestor of node is the path's point depth - k
        i, k, ids = c
        return tree.parent[i], k + 1, ids.at[depth - k].set(i, mode="drop")

    ids = jax.lax.while_loop(lambda c: c[1] <= depth, put,
                             (node, jnp.int32(0), jnp.zeros((P,), jnp.int32)))[2]
    L = depth + 2  # nodes root..node plus the goal
    pts = jnp.stack([tree.x[ids], tree.y[ids]], axis=-1)
    pts = jnp.where((jnp.arange(P) < L - 1)[:, None], pts, goal_2[None, :].astype(jnp.float32))
    return pts, jnp.where(found, L, 0).astype(jnp.int32)
