"""Start/goal problems: sampled from a key, given by hand, and drawn for MPD maps."""

import math
from pathlib import Path

import jax
import numpy as np
import pytest

from rgm_jax import geometry
from rgm_jax.data import mapio, maps, problems

_ROOT = Path(__file__).resolve().parents[1]
MPD = next(
    (p for p in (_ROOT / "shared/data/mpd", _ROOT.parent / "shared/data/mpd") if p.is_dir()),
    _ROOT / "shared/data/mpd",
)
needs_mpd = pytest.mark.skipif(not MPD.is_dir(), reason="MPD data not present")


def _cell(p):
    return int(p[1]), int(p[0])


def test_sampled_problems_are_valid_and_reachable():
    cfg = problems.ProblemConfig()
    n = 0
    for fam in maps.FAMILIES:
        for i in range(4):
            k = jax.random.key(i)
            occ = maps.generate(fam, k, 64)
            lab = problems.components(occ)
            s, g = problems.sample_problem(occ, jax.random.fold_in(k, 1), cfg)
            assert s.dtype == g.dtype == np.float64 and s.shape == g.shape == (2,)
            assert not occ[_cell(s)] and not occ[_cell(g)]
            assert lab[_cell(s)] == lab[_cell(g)] > 0
            assert math.hypot(*(s - g)) >= cfg.min_dist_frac * 64
            np.testing.assert_array_equal(s % 1, [0.5, 0.5])  # cell centres
            assert math.isfinite(geometry.optimal_cost(occ, s, g)[0])
            n += 1
    assert n == 20


def test_sampling_is_deterministic():
    occ = maps.generate("rooms", jax.random.key(5), 64)
    a = problems.sample_problem(occ, jax.random.key(9))
    b = problems.sample_problem(occ, jax.random.key(9))
    np.testing.assert_array_equal(np.stack(a), np.stack(b))
    pairs = {np.stack(problems.sample_problem(occ, jax.random.key(i))).tobytes() for i in range(8)}
    assert len(pairs) == 8
    starts, goals = problems.sample_problems(occ, jax.random.key(9), 5)
    assert starts.shape == goals.shape == (5, 2)
    for i, ki in enumerate(jax.random.split(jax.random.key(9), 5)):
        s, g = problems.sample_problem(occ, ki)
        np.testing.assert_array_equal(starts[i], s)
        np.testing.assert_array_equal(goals[i], g)


def test_min_distance_and_components_are_honoured():
    occ = np.ones((32, 32), bool)
    occ[2:6, 2:30] = False  # a wide strip, 27 cells between its end centres
    occ[20:30, 20:30] = False  # a 10 x 10 room apart from it: no far pair inside
    cfg = problems.ProblemConfig(min_dist_frac=0.8)  # 25.6 cells
    for i in range(10):
        s, g = problems.sample_problem(occ, jax.random.key(i), cfg)
        assert 2 <= s[1] < 6 and 2 <= g[1] < 6
        assert math.hypot(*(s - g)) >= 25.6
    with pytest.raises(ValueError, match="cramped.*32 x 32 map.*31.0 cells"):
        problems.sample_problem(occ, jax.random.key(0), problems.ProblemConfig(0.97), "cramped")
    with pytest.raises(ValueError, match="fewer than two free cells"):
        problems.sample_problem(np.ones((8, 8), bool), jax.random.key(0))
    # min distance 0 still gives two different cells
    tiny = np.ones((4, 4), bool)
    tiny[1, 1:3] = False
    s, g = problems.sample_problem(tiny, jax.random.key(0), problems.ProblemConfig(0.0))
    assert _cell(s) != _cell(g)


def test_config_and_argument_checks():
    with pytest.raises(ValueError, match="min_dist_frac"):
        problems.ProblemConfig(min_dist_frac=-0.1)
    with pytest.raises(ValueError, match="max_tries"):
        problems.ProblemConfig(max_tries=0)
    occ = np.zeros((8, 8), bool)
    with pytest.raises(ValueError, match="typed PRNG key"):
        problems.sample_problem(occ, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="must be bool"):
        problems.sample_problem(occ.astype(np.uint8), jax.random.key(0))


def test_hand_given_problems():
    occ = np.zeros((10, 20), bool)
    occ[:, 10] = True  # a wall: left and right halves apart
    occ[2, 3] = True
    s, g = problems.make_problem(occ, (1.5, 1.5), [8.25, 9.0])
    assert s.dtype == np.float64 and s.tolist() == [1.5, 1.5] and g.tolist() == [8.25, 9.0]
    s, g = problems.make_problem(occ, (1.2, 1.5), (1.7, 1.1))  # one cell: a trivial problem
    assert g.tolist() == [1.7, 1.1]
    bad = [
        (((1.5, 1.5, 0.0), (8.5, 8.5)), "start must be a finite"),
        (((1.5, 1.5), (np.nan, 8.5)), "goal must be a finite"),
        ((3.0, (8.5, 8.5)), "start must be a finite"),
        (((-0.1, 1.5), (8.5, 8.5)), "start=.*outside the map"),
        (((1.5, 1.5), (20.0, 8.5)), "goal=.*outside the map"),
        (((3.5, 2.5), (8.5, 8.5)), "start=.*obstacle cell \\(row 2, column 3\\)"),
        (((1.5, 1.5), (10.5, 4.0)), "goal=.*obstacle cell"),
        ((("a", "b"), (8.5, 8.5)), "start must be a finite"),
        (((1.5, 1.5), (15.5, 1.5)), "different free components"),
    ]
    for (a, b), msg in bad:
        with pytest.raises(ValueError, match=msg):
            problems.make_problem(occ, a, b)
    # a pinch (diagonal free cells touching at one corner) does not join cells for the planner
    pinch = np.ones((2, 2), bool)
    pinch[0, 0] = pinch[1, 1] = False
    with pytest.raises(ValueError, match="different free components"):
        problems.make_problem(pinch, (0.5, 0.5), (1.5, 1.5))


@needs_mpd
def test_mpd_problems():
    path = MPD / "mazes.npz"  # many free cells cut off from the goal there
    occ = mapio.load_mpd(path)[:20]
    goals = mapio.load_mpd_goals(path)[:20]
    starts, g2 = problems.mpd_problems(occ, goals, jax.random.key(0))
    np.testing.assert_array_equal(g2, goals)
    again, _ = problems.mpd_problems(occ, goals, jax.random.key(0))
    np.testing.assert_array_equal(starts, again)
    other, _ = problems.mpd_problems(occ, goals, jax.random.key(1))
    assert (other != starts).any()
    for i in range(20):
        lab = problems.components(occ[i])
        assert not occ[i][_cell(starts[i])]
        assert lab[_cell(starts[i])] == lab[_cell(goals[i])]
        d = geometry.distance_field(occ[i], goals[i])
        reach = (lab == lab[_cell(goals[i])]) & np.isfinite(d)
        reach[_cell(goals[i])] = False
        assert d[_cell(starts[i])] >= np.percentile(d[reach], 55) - 1e-9
    occ2, goals2 = occ[:2].copy(), goals[:2].copy()
    occ2[1, 0, 0] = True
    goals2[1] = (0.5, 0.5)
    with pytest.raises(ValueError, match="MPD instance 1: goal=.*obstacle cell"):
        problems.mpd_problems(occ2, goals2, jax.random.key(0))
    with pytest.raises(ValueError, match="goals_Nx2 must have shape"):
        problems.mpd_problems(occ2, goals2[:1], jax.random.key(0))


def test_bugtrap_starts_inside_the_trap():
    from rgm_jax.data import maps

    for i in range(5):
        lay = maps.layout("bugtrap", jax.random.key(i))
        occ = maps.rasterise(lay, 64)
        inside = maps.trap_interior(lay, 64)
        assert inside.any() and not (inside & occ).any()
        starts, goals = problems.sample_problems(occ, jax.random.key(50 + i), 6, inside=inside)
        cells = np.floor(starts).astype(int)
        assert inside[cells[:, 1], cells[:, 0]].all()
        # The goal still obeys the distance rule, and the way out of the trap exists.
        assert (np.linalg.norm(goals - starts, axis=1) >= 0.5 * 64 - 1e-9).all()
        for s, g in zip(starts, goals, strict=True):
            assert np.isfinite(geometry.optimal_cost(occ, s, g)[0])
