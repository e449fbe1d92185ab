"""The map the model sees at a coarser grid (``geometry.coarse_occupancy``): walls and gaps kept,
against the planning grid's own connectivity (scipy's labelling, independent of the code)."""

import jax
import numpy as np
import pytest
import scipy.ndimage

from rgm_jax import encodings, geometry
from rgm_jax.data import maps
from rgm_jax.geometry.resample import block_index


def _wall_with_gap(gap: int) -> np.ndarray:
    occ = np.zeros((201, 201), bool)
    occ[95:106, :] = True  # a wall 11 cells thick across the map
    occ[95:106, 100:100 + gap] = False
    return occ


def _parts(occ_c):
    return scipy.ndimage.label(~occ_c)[1]


def test_one_cell_gap_stays_open_and_one_cell_wall_stays_closed():
    gap = _wall_with_gap(1)
    c, unjoined = geometry.coarse_occupancy(gap, 64)
    assert _parts(c) == 1 and unjoined == 0
    assert (~c).sum() > 0.8 * 64 * 64  # the wall's width, not the map, is what was carved
    # area resampling closes it (what the rule is for)
    assert _parts(encodings.to_model_res(gap[None], 64)[0] > 0.5) == 2
    wall = np.zeros((201, 201), bool)
    wall[:, 100] = True  # one cell wide, a third of a model cell
    c, _ = geometry.coarse_occupancy(wall, 64)
    assert _parts(c) == 2
    assert _parts(encodings.to_model_res(wall[None], 64)[0] > 0.5) == 1  # area opens it
    # and a one-cell wall with a one-cell gap in it: both kept
    wall[150, 100] = False
    assert _parts(geometry.coarse_occupancy(wall, 64)[0]) == 1
    # encodings.model_maps is the rule
    np.testing.assert_array_equal(encodings.model_maps(np.stack([gap, wall]), 64),
                                  np.stack([geometry.coarse_occupancy(o, 64)[0]
                                            for o in (gap, wall)]))


def _check_topology(occ, occ_c) -> int:
    """No wall opened: each coarse free component lies in one planning component, and two
    free coarse neighbours share a free planning-cell edge. Returns the gaps closed: how many
    more coarse components than planning components they meet."""
    H, W = occ.shape
    s = occ_c.shape[0]
    rb, cb = block_index(H, s), block_index(W, s)
    lab, _ = scipy.ndimage.label(~occ)
    clab, _ = scipy.ndimage.label(~occ_c)
    cf = clab[rb][:, cb]  # each planning cell's coarse component (0: obstacle there)
    pairs = np.unique(np.stack([cf[~occ & (cf > 0)], lab[~occ & (cf > 0)]], 1), axis=0)
    assert len(np.unique(pairs[:, 0])) == len(pairs), "a coarse component spans two"
    blk_r, blk_c = np.meshgrid(rb, cb, indexing="ij")
    for ax in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[ax], b[ax] = slice(None, -1), slice(1, None)
        fa, fb = ~occ[tuple(a)], ~occ[tuple(b)]
        br, bc = blk_r[tuple(a)], blk_c[tuple(a)]
        cross = (blk_r[tuple(a)] != blk_r[tuple(b)]) | (blk_c[tuple(a)] != blk_c[tuple(b)])
        touch = np.zeros((s, s), bool)
        e = fa & fb & cross
        touch[br[e], bc[e]] = True
        ca, cb2 = [slice(None), slice(None)], [slice(None), slice(None)]
        ca[ax], cb2[ax] = slice(None, -1), slice(1, None)
        both = ~occ_c[tuple(ca)] & ~occ_c[tuple(cb2)]
        assert not (both & ~touch[tuple(ca)]).any(), "free neighbours without a free edge"
    return len(pairs) - len(np.unique(pairs[:, 1]))


@pytest.mark.parametrize("fam", maps.FAMILIES)
def test_family_maps_at_201_keep_their_topology_at_64(fam):
    for i in range(6):
        occ = maps.rasterise(maps.layout(fam, jax.random.key(500 + i)), 201)
        c, unjoined = geometry.coarse_occupancy(occ, 64)
        assert unjoined == 0 and _check_topology(occ, c) == 0
        # close to what the family draws at 64 itself (the obstacle share within 3 points:
        # walls thinner than a model cell are kept, where drawing at 64 can lose them)
        assert abs(c.mean() - maps.rasterise(maps.layout(fam, jax.random.key(500 + i)),
                                             64).mean()) < 0.03


def test_random_clutter_keeps_its_topology():
    """Single-cell obstacles and thin walls the families never draw: what remains joined and
    split is still the planning grid's (gaps that cannot be drawn counted, not opened)."""
    rng = np.random.default_rng(0)
    closed = 0
    for _ in range(4):
        occ = rng.random((137, 170)) < 0.08
        for _ in range(6):  # thin walls with one-cell gaps
            r = rng.integers(0, 137)
            occ[r, :] = True
            occ[r, rng.integers(0, 170, 3)] = False
        c, unjoined = geometry.coarse_occupancy(occ, 48)
        assert _check_topology(occ, c) == unjoined
        closed += unjoined
    assert closed < 20  # most gaps are kept even here


def test_identity_and_upsampled_maps():
    occ = maps.rasterise(maps.layout("maze", jax.random.key(3)), 64)
    np.testing.assert_array_equal(geometry.coarse_occupancy(occ, 64)[0], occ)
    up = np.kron(occ, np.ones((3, 3), bool))  # a map made k x k finer comes back exactly
    np.testing.assert_array_equal(geometry.coarse_occupancy(up, 64)[0], occ)
    with pytest.raises(ValueError, match="at least 64"):
        geometry.coarse_occupancy(occ[:40], 64)
