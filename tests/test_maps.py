"""The procedural map families and the MPD loader."""

from pathlib import Path

import jax
import numpy as np
import pytest
from scipy import ndimage

from rgm_jax import geometry
from rgm_jax.data import mapio, maps

_ROOT = Path(__file__).resolve().parents[1]
# the published MPD files sit in shared/data/mpd beside (or inside) the checkout
MPD = next(
    (p for p in (_ROOT / "shared/data/mpd", _ROOT.parent / "shared/data/mpd") if p.is_dir()),
    _ROOT / "shared/data/mpd",
)
# free fraction per file, from MPD's README
MPD_FREE = {
    "alternating_gaps": 0.83, "bugtrap_forest": 0.84, "forest": 0.83, "gaps_and_forest": 0.64,
    "mazes": 0.89, "multiple_bugtraps": 0.90, "shifting_gaps": 0.83, "single_bugtrap": 0.94,
}  # fmt: skip
# obstacle fraction range per family at 64 x 64 (measured over 200 keys, with a margin)
OBSTACLE_RANGE = {
    "forest": (0.02, 0.25), "bugtrap": (0.01, 0.18), "maze": (0.05, 0.25),
    "gaps": (0.015, 0.28), "rooms": (0.02, 0.18),
}  # fmt: skip
needs_mpd = pytest.mark.skipif(not MPD.is_dir(), reason="MPD data not present")


def _components(occ):
    lab, n = ndimage.label(~occ)
    return lab, n, np.bincount(lab.ravel())[1:]


@pytest.mark.parametrize("family", maps.FAMILIES)
def test_deterministic_and_keyed(family):
    k = jax.random.key(7)
    a = maps.generate(family, k, 64)
    assert a.dtype == np.bool_ and a.shape == (64, 64)
    assert a.tobytes() == maps.generate(family, jax.random.key(7), 64).tobytes()
    others = [maps.generate(family, jax.random.key(i), 64).tobytes() for i in range(5)]
    assert len(set(others)) == 5
    assert getattr(maps, family)(k, 64).tobytes() == a.tobytes()


def test_batch_splits_the_key():
    k = jax.random.key(3)
    b = maps.generate_batch("rooms", k, 3, 32, 40)
    assert b.shape == (3, 32, 40) and b.dtype == np.bool_
    for i, ki in enumerate(jax.random.split(k, 3)):
        np.testing.assert_array_equal(b[i], maps.generate("rooms", ki, 32, 40))


@pytest.mark.parametrize("family", maps.FAMILIES)
def test_layout_does_not_depend_on_resolution(family):
    for i in range(5):
        k = jax.random.key(100 + i)
        coarse = maps.generate(family, k, 64)
        fine = maps.generate(family, k, 128).reshape(64, 2, 64, 2).mean(axis=(1, 3)) >= 0.5
        assert (fine == coarse).mean() >= 0.9
        big = maps.generate(family, k, 201)  # not a multiple: sample it at the coarse centres
        idx = np.floor((np.arange(64) + 0.5) * 201 / 64).astype(int)
        assert (big[np.ix_(idx, idx)] == coarse).mean() >= 0.9


@pytest.mark.parametrize("family", maps.FAMILIES)
def test_free_space_and_obstacle_fraction(family):
    lo, hi = OBSTACLE_RANGE[family]
    for i in range(20):
        occ = maps.generate(family, jax.random.key(i), 64)
        assert lo <= occ.mean() <= hi, (i, occ.mean())
        _, n, sizes = _components(occ)
        assert sizes.max() >= 0.4 * occ.size
        if family != "forest":  # walls with gaps, doors, traps: everything must stay reachable
            assert n == 1, (i, n)


@pytest.mark.parametrize("family", ["maze", "gaps", "rooms", "bugtrap"])
def test_passable_at_other_sizes(family):
    for H, W in ((32, 32), (48, 80), (201, 201)):
        for i in range(3):
            occ = maps.generate(family, jax.random.key(i), H, W)
            assert occ.shape == (H, W)
            assert _components(occ)[1] == 1


def test_bugtraps_are_u_shaped():
    seen_sides = set()
    for i in range(20):
        k = jax.random.key(i)
        lay = maps.layout("bugtrap", k)
        occ = maps.rasterise(lay, 64)
        lab, _, _ = _components(occ)
        assert 1 <= len(lay.traps_Tx5) <= 3
        for x0, y0, x1, y1, side in lay.traps_Tx5:
            side = int(side)
            seen_sides.add(side)
            box = maps.rasterise(maps.Layout(np.array([[x0, y0, x1, y1]]), lay.traps_Tx5), 64)
            rows, cols = np.nonzero(box)
            r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
            walls = {0: occ[r0:r1 + 1, c0], 1: occ[r0:r1 + 1, c1],
                     2: occ[r0, c0:c1 + 1], 3: occ[r1, c0:c1 + 1]}  # fmt: skip
            for s, line in walls.items():  # three closed sides, the open one (mostly) free
                assert line.all() if s != side else line.mean() < 0.5, (i, s, side)
            inner = np.array([(c0 + c1 + 1) / 2, (r0 + r1 + 1) / 2])  # (x, y) inside the trap
            assert not occ[int(inner[1]), int(inner[0])]
            assert lab[int(inner[1]), int(inner[0])] == 1  # reachable through the mouth
            # straight out through the back wall: blocked; out through the mouth: free
            out = {0: (c0 - 2, inner[1]), 1: (c1 + 3, inner[1]),
                   2: (inner[0], r0 - 2), 3: (inner[0], r1 + 3)}  # fmt: skip
            back = {0: 1, 1: 0, 2: 3, 3: 2}[side]
            assert not geometry.segment_free_np(occ, inner, np.array(out[back]))
            assert geometry.segment_free_np(occ, inner, np.array(out[side]))
    assert seen_sides == {0, 1, 2, 3}


def test_mazes_and_rooms_connect_everything():
    for i in range(20):
        for fam in ("maze", "rooms"):
            occ = maps.generate(fam, jax.random.key(1000 + i), 64)
            assert _components(occ)[1] == 1
    # a perfect maze on nr x nc coarse cells keeps (nr - 1) (nc - 1) of its inner walls
    n_walls = {len(maps.layout("maze", jax.random.key(i)).rects_Kx4) for i in range(30)}
    assert n_walls <= {(a - 1) * (b - 1) for a in range(5, 9) for b in range(5, 9)}


def test_split_and_bad_arguments():
    s = maps.MapSplit()
    assert s.train == ("bugtrap", "gaps", "rooms") and s.unseen == ("forest", "maze")
    assert set(s.train) | set(s.unseen) == set(maps.FAMILIES)
    with pytest.raises(ValueError, match="unknown map family 'caves'"):
        maps.MapSplit(train=("caves",))
    with pytest.raises(ValueError, match="both in train and unseen"):
        maps.MapSplit(train=("maze",), unseen=("maze",))
    with pytest.raises(ValueError, match="unknown map family"):
        maps.generate("caves", jax.random.key(0), 64)
    with pytest.raises(ValueError, match="typed PRNG key"):
        maps.generate("forest", jax.random.PRNGKey(0), 64)


@needs_mpd
@pytest.mark.parametrize("name", sorted(MPD_FREE))
def test_mpd_files(name):
    path = MPD / f"{name}.npz"
    occ = mapio.load_mpd(path)
    assert occ.shape == (100, 32, 32) and occ.dtype == np.bool_
    assert abs((1 - occ.mean()) - MPD_FREE[name]) <= 0.03
    goals = mapio.load_mpd_goals(path, "test")
    assert goals.shape == (100, 2)
    r, c = (goals[:, 1] - 0.5).astype(int), (goals[:, 0] - 0.5).astype(int)
    assert not occ[np.arange(100), r, c].any()


@needs_mpd
def test_mpd_splits():
    path = MPD / "forest.npz"
    assert mapio.load_mpd(path, "train").shape == (800, 32, 32)
    assert mapio.load_mpd(path, "validation").shape == (100, 32, 32)
    with pytest.raises(ValueError, match="split must be one of"):
        mapio.load_mpd(path, "dev")


def test_bad_mpd_files(tmp_path):
    occ = np.ones((4, 8, 8), np.float32)
    occ[:, 2, 2:6] = 0
    goal = np.zeros((4, 1, 8, 8))
    goal[:, 0, 6, 6] = 1

    def write(name, **arrays):
        p = tmp_path / name
        np.savez(p, **arrays)
        return p

    cases = [
        (write("nomaps.npz", arr_1=goal), "nomaps.npz.*no array 'arr_8'"),
        (write("flat.npz", arr_8=occ[0], arr_9=goal), "flat.npz.*shape \\(n, H, W\\)"),
        (write("grey.npz", arr_8=occ * 0.5, arr_9=goal), "grey.npz.*0 \\(obstacle\\) and 1"),
        (write("full.npz", arr_8=occ * 0, arr_9=goal), "full.npz.*no free cell"),
    ]
    for p, msg in cases:
        with pytest.raises(mapio.MapFormatError, match=msg):
            mapio.load_mpd(p)
    good = write("good.npz", arr_8=occ, arr_9=goal)
    assert mapio.load_mpd(good).shape == (4, 8, 8)
    np.testing.assert_array_equal(mapio.load_mpd_goals(good), [[6.5, 6.5]] * 4)
    two = goal.copy()
    two[1, 0, 0, 0] = 1
    on_wall = np.zeros_like(goal)
    on_wall[:, 0, 2, 3] = 1
    cases = [
        (write("nogoal.npz", arr_8=occ), "nogoal.npz.*no array 'arr_9'"),
        (write("shape.npz", arr_8=occ, arr_9=goal[:3]), "shape.npz.*goals must have shape"),
        (write("two.npz", arr_8=occ, arr_9=two), "two.npz.*goal map 1 marks 2 cells"),
        (write("wall.npz", arr_8=occ, arr_9=on_wall), "wall.npz.*goal 0.*on an obstacle"),
    ]
    for p, msg in cases:
        with pytest.raises(mapio.MapFormatError, match=msg):
            mapio.load_mpd_goals(p)
    np.save(tmp_path / "one.npy", occ)
    with pytest.raises(mapio.MapFormatError, match="one.npy.*not an .npz archive"):
        mapio.load_mpd(tmp_path / "one.npy")
    text = tmp_path / "text.npz"
    text.write_text("not a zip")
    with pytest.raises(mapio.MapFormatError, match="text.npz.*not a readable"):
        mapio.load_mpd(text)
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        mapio.load_mpd(tmp_path / "missing.npz")


# ---------------------------------------------------------------------------------------------
# the fixed family
# ---------------------------------------------------------------------------------------------

# sha256 of np.packbits(occ) at 64 x 64, made by the planner benchmark's own generator before
# the maps moved here: the benchmark's problems (and its published numbers) stay the same
FIXED_SHA256_64 = {
    "wall_gap": "3be387a03c227e32", "bug_trap": "cb06f6ee0483028a",
    "narrow_passage": "1e9fe548009dfd76", "forest_20": "e3828ddd3878df01",
    "two_walls": "250c7146e1f98c1d", "forest_30": "43d7cd47342bcc88",
    "open": "076a27c79e5ace2a", "forest_10": "3a3b4a79fce5d7b7",
}  # fmt: skip
FIXED_SIZES = ((32, 32), (64, 64), (48, 80), (100, 100), (201, 201))
EIGHT = np.ones((3, 3), bool)  # 8-connectivity: a diagonal step through a pinch counts


def _fixed(name, H, W=None):
    return dict(maps.fixed_maps(H, W))[name]


def _runs(mask_1d):
    """(first, end) of each run of True in a 1-D mask."""
    d = np.diff(np.concatenate([[0], mask_1d.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def _wall_columns(occ):
    """The columns of vertical walls (more than a third blocked), as runs (c0, c1)."""
    return _runs(occ.mean(axis=0) > 1 / 3)


def _same_component(occ, a, b, structure=None):
    """Whether some free cell of mask ``a`` and some of mask ``b`` are joined by free cells."""
    lab, _ = ndimage.label(~occ, structure=structure)
    return bool(set(np.unique(lab[a & ~occ])) & set(np.unique(lab[b & ~occ])) - {0})


def test_fixed_maps_keep_the_benchmark_bytes():
    import hashlib

    got = maps.fixed_maps()
    assert [n for n, _ in got] == list(maps.FIXED_MAPS) == list(FIXED_SHA256_64)
    for name, occ in got:
        assert occ.shape == (64, 64) and occ.dtype == np.bool_
        assert hashlib.sha256(np.packbits(occ).tobytes()).hexdigest()[:16] == \
            FIXED_SHA256_64[name], name


def test_fixed_family_is_deterministic_and_a_family_like_the_others():
    for H, W in FIXED_SIZES:
        a, b = maps.fixed_maps(H, W), maps.fixed_maps(H, W)
        for (na, oa), (nb, ob) in zip(a, b, strict=True):
            assert na == nb and oa.shape == (H, W) and oa.dtype == np.bool_
            assert oa.tobytes() == ob.tobytes()
        assert len({o.tobytes() for _, o in a}) == len(a)  # eight different maps
    by_bytes = {o.tobytes(): n for n, o in maps.fixed_maps(64)}
    drawn = []
    for i in range(40):
        k = jax.random.key(i)
        occ = maps.generate("fixed", k, 64)
        assert occ.tobytes() == maps.generate("fixed", jax.random.key(i), 64).tobytes()
        assert occ.tobytes() == maps.fixed(k, 64).tobytes()
        assert occ.tobytes() == maps.rasterise(maps.layout("fixed", k), 64).tobytes()
        drawn.append(by_bytes[occ.tobytes()])  # KeyError: not one of the fixed maps
    assert set(drawn) == set(maps.FIXED_MAPS)
    batch = maps.generate_batch("fixed", jax.random.key(0), 3, 48, 80)
    for i, ki in enumerate(jax.random.split(jax.random.key(0), 3)):
        np.testing.assert_array_equal(batch[i], maps.generate("fixed", ki, 48, 80))
    assert "fixed" in maps.ALL_FAMILIES and "fixed" not in maps.FAMILIES
    with pytest.raises(ValueError, match="unknown fixed map 'maze'"):
        maps.fixed_layout("maze")
    with pytest.raises(ValueError, match="'caves'.*'fixed'"):
        maps.generate("caves", jax.random.key(0), 64)


@pytest.mark.parametrize("H,W", FIXED_SIZES)
def test_fixed_regions_are_free_and_joined(H, W):
    for name, occ in maps.fixed_maps(H, W):
        start, goal = maps.fixed_regions(name, H, W)
        assert start.shape == goal.shape == (H, W)
        assert start.any() and goal.any(), name
        assert not (occ & start).any() and not (occ & goal).any(), name
        assert _same_component(occ, start, goal), name
    start, goal = maps.fixed_regions("bug_trap", H, W)
    x0, y0, x1, y1, _ = maps.fixed_layout("bug_trap").traps_Tx5[0]
    rows, cols = np.nonzero(start)
    assert rows.min() >= y0 * H and rows.max() < y1 * H  # inside the cup's box
    assert cols.min() >= x0 * W and cols.max() < x1 * W
    assert np.nonzero(goal)[1].min() >= 7 * W // 8 - 1  # the right eighth


@pytest.mark.parametrize("name,thick,gap,where", [
    ("wall_gap", 4, 6, (0.0, 0.25)),  # the gap near the top
    ("narrow_passage", 6, 2, (0.5, 0.7)),  # just below the middle
])  # fmt: skip
@pytest.mark.parametrize("H,W", FIXED_SIZES)
def test_a_wall_with_exactly_one_gap(name, thick, gap, where, H, W):
    occ = _fixed(name, H, W)
    walls = _wall_columns(occ)
    assert len(walls) == 1, walls
    c0, c1 = walls[0]
    assert abs((c1 - c0) - thick * W / 64) <= 1
    band = occ[:, c0:c1]
    assert (band.all(axis=1) | ~band.any(axis=1)).all()  # each row of the wall: solid or open
    gaps = _runs(~band.any(axis=1))
    assert len(gaps) == 1, gaps
    r0, r1 = gaps[0]
    assert abs((r1 - r0) - gap * H / 64) <= 1 and r1 - r0 >= 1
    assert where[0] * H <= r0 and r1 <= where[1] * H
    left, right = np.zeros_like(occ), np.zeros_like(occ)
    left[:, :c0], right[:, c1:] = True, True
    assert not occ[:, :c0].any() and not occ[:, c1:].any()
    assert _same_component(occ, left, right)  # through the gap, 4-connected
    shut = occ.copy()
    shut[r0:r1, c0:c1] = True
    assert not _same_component(shut, left, right, EIGHT)  # and only through it


@pytest.mark.parametrize("H,W", FIXED_SIZES)
def test_two_walls_make_an_s_route(H, W):
    occ = _fixed("two_walls", H, W)
    walls = _wall_columns(occ)
    assert len(walls) == 2, walls
    (a0, a1), (b0, b1) = walls
    first, second = _runs(~occ[:, a0:a1].any(axis=1)), _runs(~occ[:, b0:b1].any(axis=1))
    assert len(first) == len(second) == 1
    assert first[0][1] == H and 0.2 * H <= first[0][1] - first[0][0] <= 0.3 * H  # at the bottom
    assert second[0][0] == 0 and 0.2 * H <= second[0][1] <= 0.3 * H  # at the top
    assert ndimage.label(~occ)[1] == 1
    mid = np.array([[1.0, H / 2], [W - 1.0, H / 2]])
    assert not geometry.segment_free_np(occ, mid[0], mid[1])  # no straight way across


@pytest.mark.parametrize("H,W", FIXED_SIZES)
def test_bug_trap_opens_only_to_the_left(H, W):
    occ = _fixed("bug_trap", H, W)
    start, goal = maps.fixed_regions("bug_trap", H, W)
    lay = maps.fixed_layout("bug_trap")
    x0, y0, x1, y1, side = lay.traps_Tx5[0]
    assert side == 0
    box = maps.rasterise(maps.Layout(np.array([[x0, y0, x1, y1]]), lay.traps_Tx5), H, W)
    rows, cols = np.nonzero(box)
    r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
    assert occ[r0, c0:c1 + 1].all() and occ[r1, c0:c1 + 1].all()  # top and bottom
    assert occ[r0:r1 + 1, c1].all()  # the back, facing the goal
    mouth = _runs(~occ[r0:r1 + 1, c0])
    assert len(mouth) == 1
    m0, m1 = mouth[0]
    assert abs((m1 - m0) - 16 * H / 64) <= 1
    assert _same_component(occ, start, goal)
    shut = occ.copy()
    shut[r0 + m0:r0 + m1, c0] = True
    assert not _same_component(shut, start, goal, EIGHT)  # the mouth is the only way out
    inner = np.array([(c0 + c1 + 1) / 2, (r0 + r1 + 1) / 2])
    assert start[int(inner[1]), int(inner[0])]
    assert not geometry.segment_free_np(occ, inner, np.array([W - 0.5, inner[1]]))
    assert geometry.segment_free_np(occ, inner, np.array([c0 - 1.0, inner[1]]))


@pytest.mark.parametrize("H,W", FIXED_SIZES)
def test_forests_and_the_open_map(H, W):
    got = dict(maps.fixed_maps(H, W))
    assert not got["open"].any()
    for name, density in (("forest_10", 0.10), ("forest_20", 0.20), ("forest_30", 0.30)):
        occ = got[name]
        if (H, W) == (64, 64):  # blocks of at most 8 x 8 cells until the density is reached
            assert density <= occ.mean() < density + 64 / occ.size, name
        else:
            assert abs(occ.mean() - density) <= 0.03, (name, occ.mean())
        assert _components(occ)[2].max() >= 0.5 * occ.size
