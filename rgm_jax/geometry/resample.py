"""A map at a coarser grid without opening a wall or closing a gap: what the model sees.

A map planned at 201 x 201 reaches the model at 64 x 64, ~3.14 planning cells a model cell.
Area resampling (an obstacle where over half the cell is one) erases a one-cell wall (a third
of a model cell) and closes a one-cell gap in a thick wall: the model is shown a map whose
free space joins where the planner's does not, or splits where it joins. Here:

1. Blocks: every model cell owns the planning cells whose centres it contains (they
   partition the map, as ``encodings.to_model_res``'s "max").
2. Walls kept: from the area rule (free where more than half the block is), free cells are
   dropped until every free model cell's free planning cells are one 4-connected piece inside
   its block, and every two free model cells side by side share a free planning-cell edge
   (of two that do not, the one with less free space goes).
3. Gaps kept: where that splits a free component of the planning grid into pieces, the
   pieces are joined again by a shortest chain of model cells that keep the rules of 2 (with
   every free cell they meet, not only their neighbours on the chain), each of them free in
   a single piece that belongs to that component.

Under those rules two model cells joined in the coarse free space are joined in the planning
grid by a path through their blocks, so no wall is ever opened (not even a shortcut inside a
component). A gap is closed only where no chain meets the rules (a gap narrower than a model
cell running beside a wall inside that cell, which cannot be drawn at this size without
opening the wall): ``coarse_occupancy`` counts those as ``unjoined``. A component with no
free model cell after 2 (a pocket narrower than a model cell) stays an obstacle.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import scipy.ndimage


def block_index(n: int, size: int) -> np.ndarray:
    """The coarse cell (of ``size``) holding each of ``n`` fine cells' centres: int ``[n]``."""
    return np.minimum(((np.arange(n) + 0.5) * size / n).astype(np.int64), size - 1)


def _sub_blocks(free, rb, cb):
    """Each free fine cell's piece within its block (4-connected inside the block only): int
    ``[H, W]``, 0 on obstacles. Separator lines between blocks keep pieces inside them."""
    H, W = free.shape
    rows = np.arange(H) + rb  # one separator row before every new block row
    cols = np.arange(W) + cb
    grid = np.zeros((H + rb[-1], W + cb[-1]), bool)
    grid[np.ix_(rows, cols)] = free
    lab, _ = scipy.ndimage.label(grid)
    return lab[np.ix_(rows, cols)]


def coarse_occupancy(occ_HxW, size: int) -> tuple[np.ndarray, int]:
    """A map ``[H, W]`` (True = obstacle, H and W at least ``size``) at ``[size, size]``, with
    its walls and gaps kept (module docstring); and how many gaps could not be kept."""
    occ = np.asarray(occ_HxW, bool)
    H, W = occ.shape
    if min(H, W) < size:
        raise ValueError(f"coarse_occupancy: the map {occ.shape} must be at least {size} "
                         "cells a side")
    if (H, W) == (size, size):
        return occ.copy(), 0
    free = ~occ
    rb, cb = block_index(H, size), block_index(W, size)
    blk = rb[:, None] * size + cb[None, :]  # [H, W]
    n = size * size
    n_all = np.bincount(blk.ravel(), minlength=n)
    n_free = np.bincount(blk.ravel(), weights=free.ravel(), minlength=n)
    sub = _sub_blocks(free, rb, cb).ravel()
    f_idx = np.flatnonzero(free.ravel())
    sub_blk = np.zeros(sub.max() + 1, np.int64)  # a piece lies in one block
    sub_blk[sub[f_idx]] = blk.ravel()[f_idx]
    n_sub = np.bincount(sub_blk[1:], minlength=n)
    lab, _ = scipy.ndimage.label(free)  # the planning grid's free components, 4-connected
    comp = np.zeros(n, np.int64)  # a free block's component (one, where n_sub == 1)
    comp[blk.ravel()[f_idx]] = lab.ravel()[f_idx]
    carvable = n_sub == 1
    # touch_h[r, c]: blocks (r, c) and (r, c + 1) share a free fine edge; touch_v likewise.
    blk2 = blk.reshape(H, W)
    touch_h = np.zeros((size, size - 1), bool)
    e = free[:, :-1] & free[:, 1:] & (blk2[:, :-1] != blk2[:, 1:])
    left = blk2[:, :-1][e]
    touch_h[left // size, left % size] = True
    touch_v = np.zeros((size - 1, size), bool)
    e = free[:-1] & free[1:] & (blk2[:-1] != blk2[1:])
    touch_v.ravel()[blk2[:-1][e]] = True

    # Start from the area rule (free where most of the block is) and drop cells until every
    # free cell is one piece of free space and every two free neighbours touch.
    F = ((n_free > 0.5 * n_all) & carvable).reshape(size, size)
    frac = (n_free / n_all).reshape(size, size)
    while True:
        bad_h = F[:, :-1] & F[:, 1:] & ~touch_h
        bad_v = F[:-1] & F[1:] & ~touch_v
        if not (bad_h.any() or bad_v.any()):
            break
        drop = np.zeros_like(F)
        # of two free neighbours that do not touch, the one with less free space goes
        left = frac[:, :-1] <= frac[:, 1:]
        drop[:, :-1] |= bad_h & left
        drop[:, 1:] |= bad_h & ~left
        up = frac[:-1] <= frac[1:]
        drop[:-1] |= bad_v & up
        drop[1:] |= bad_v & ~up
        F &= ~drop
    free_C = F.ravel()

    def touches(c, d):  # c and d side by side
        r, q = divmod(min(c, d), size)
        return touch_h[r, q] if abs(c - d) == 1 else touch_v[r, q]

    pieces, n_pieces = scipy.ndimage.label(F)
    piece_comp = np.zeros(n_pieces + 1, np.int64)
    piece_comp[pieces.ravel()[free_C]] = comp[free_C]
    per_comp = np.bincount(piece_comp[1:], minlength=lab.max() + 1)
    unjoined = 0
    banned = set()

    def nbrs(c):
        r, q = divmod(c, size)
        if r > 0:
            yield c - size
        if r < size - 1:
            yield c + size
        if q > 0:
            yield c - 1
        if q < size - 1:
            yield c + 1

    def admissible(c, k):  # a carved c meets every free neighbour through a free edge
        return c not in banned and carvable[c] and comp[c] == k and all(
            touches(c, d) for d in nbrs(c) if free_C[d])

    for k in np.flatnonzero(per_comp >= 2):
        while True:
            cur, _ = scipy.ndimage.label(free_C.reshape(size, size))
            cur = cur.ravel()
            ids = np.unique(cur[free_C & (comp == k)])
            if len(ids) < 2:
                break
            main = ids[int(np.argmax([(cur == i).sum() for i in ids]))]
            goal = set(ids.tolist()) - {int(main)}
            prev = {int(c): -1 for c in np.flatnonzero(cur == main)}
            q = deque(prev)
            hit = None
            while q and hit is None:
                c = q.popleft()
                for d in nbrs(c):
                    if d in prev or not touches(c, d):
                        continue
                    if free_C[d]:
                        if cur[d] in goal:
                            prev[d], hit = c, d
                            break
                        continue  # another free piece: reached through its own cells only
                    if admissible(d, k):
                        prev[d] = c
                        q.append(d)
            if hit is None:
                unjoined += len(goal)
                break
            chain, c = [], prev[hit]
            while c != -1 and not free_C[c]:
                chain.append(c)
                c = prev[c]
            # Two cells of the chain that meet off it must touch too: carve one by one, and a
            # cell that no longer may be is left out of the next search.
            for c in chain:
                if not admissible(c, k):
                    banned.add(c)
                    break
                free_C[c] = True
    return ~free_C.reshape(size, size), unjoined
