"""Heuristic metrics by hand, the speedup statistic, and planning runs with an oracle."""

import jax
import numpy as np
import pytest

from rgm_jax import evaluate, geometry, stats
from rgm_jax.eval_suite import spread_over_maps


def _wall_map():
    occ = np.zeros((1, 8, 8), bool)
    occ[0, 1:7, 4] = True  # a wall in column 4, open in rows 0 and 7
    return occ, np.array([[1.5, 4.5]]), np.array([[6.5, 4.5]])


def test_metrics_by_hand():
    occ, s, g = _wall_map()
    h = np.zeros((1, 8, 8), np.float32)
    h[0, 0, 1:7] = 1.0  # across the top row, round the wall
    h[0, 1:4, 1] = h[0, 1:4, 6] = 1.0  # down to the start's and the goal's rows
    m = evaluate.heuristic_metrics(h, occ, s, g)
    assert m["safe"][0] and m["connected"][0] and m["mass_on_obstacles"][0] == 0
    assert m["area_ratio"][0] == pytest.approx(12 / 58)
    broken = h.copy()
    broken[0, 0, 3] = 0.0
    assert not evaluate.heuristic_metrics(broken, occ, s, g)["connected"][0]
    through = broken.copy()
    through[0, 4, 2:7] = 0.8  # a straight line through the wall, the way round broken
    mt = evaluate.heuristic_metrics(through, occ, s, g)
    assert not mt["safe"][0]
    assert not mt["connected"][0]  # obstacle cells never join a chain
    assert mt["mass_on_obstacles"][0] == pytest.approx(0.8 / (11 + 5 * 0.8))
    gt = np.zeros_like(h)
    gt[0, 0, 0:8] = 1.0  # 8 cells, 6 shared with H (12 cells)
    mg = evaluate.heuristic_metrics(h, occ, s, g, gt)
    assert mg["iou"][0] == pytest.approx(6 / 14) and mg["dice"][0] == pytest.approx(12 / 20)
    with pytest.raises(ValueError, match="must be equal"):
        evaluate.heuristic_metrics(h[:, :4], occ, s, g)


def test_speedup_statistic():
    rng = np.random.default_rng(0)
    new = rng.uniform(100, 1000, (16, 40))
    key, T = jax.random.key(0), 4000
    sp = evaluate.speedup(3 * new, new, key, T)
    assert sp["median"] == pytest.approx(3) and sp["ci95"] == pytest.approx([3, 3])
    assert sp["problems"] == 40 and sp["maps"] == 40 and sp["runs"] == 640
    base = new * rng.uniform(1, 3.9, (1, 40))
    sp = evaluate.speedup(base, new, key, T)
    assert sp["ci95"][0] <= sp["median"] <= sp["ci95"][1] and 1 < sp["median"] < 3.9
    # censored at the budget, not infinite: every problem counts, with its success beside it
    never = np.full((16, 40), np.inf)
    sp = evaluate.speedup(never, never, key, T)
    assert sp["median"] == 1 and sp["problems"] == 40 and sp["success_base"] == 0
    sp = evaluate.speedup(never, new, key, T)
    assert np.isfinite(sp["median"]) and sp["median"] == pytest.approx(
        np.median(T / new.mean(0)))
    assert sp["success_base"] == 0 and sp["success_new"] == 1
    with pytest.raises(ValueError, match="must be equal"):
        evaluate.speedup(new[:, :3], new, key, T)


def test_restricted_mean_counts_censored_runs_at_the_budget():
    it = np.array([[100.0, np.inf], [300.0, np.inf], [np.inf, 50.0]])
    np.testing.assert_allclose(stats.restricted_mean(it, 1000), [(100 + 300 + 1000) / 3,
                                                                 (1000 + 1000 + 50) / 3])
    assert stats.success(it, 1000) == pytest.approx(3 / 6)
    with pytest.raises(ValueError, match="budget"):
        stats.restricted_mean(it, 0)


def test_bootstrap_resamples_maps_then_runs():
    """Problems on one map move together: with every problem on one map, only the runs are
    resampled, so a set whose per-problem ratios differ but whose runs are identical has a
    zero-width interval; with a map per problem the interval opens up."""
    rng = np.random.default_rng(1)
    new = np.tile(rng.uniform(100, 500, (1, 30)), (8, 1))  # identical runs within a problem
    base = new * rng.uniform(1, 4, (1, 30))
    one_map = stats.speedup(base, new, 4000, np.random.default_rng(0), map_id_B=np.zeros(30))
    assert one_map["maps"] == 1 and one_map["ci95"][0] == one_map["ci95"][1] == one_map["median"]
    many = stats.speedup(base, new, 4000, np.random.default_rng(0))
    assert many["ci95"][0] < many["median"] < many["ci95"][1]
    # pairs are kept: run k of both methods is resampled together, so two methods with the
    # same runs give exactly 1 in every resample
    twin = rng.uniform(100, 500, (8, 30))
    exact = stats.speedup(twin, twin.copy(), 4000, np.random.default_rng(0))
    assert exact["ci95"] == [1.0, 1.0] and exact["median"] == 1.0


def test_map_ids_name_layouts():
    occ = np.zeros((4, 8, 8), bool)
    occ[1, 2, 2] = occ[3, 2, 2] = True
    ids = evaluate.map_ids(occ)
    assert ids[0] == ids[2] and ids[1] == ids[3] and ids[0] != ids[1]


def test_planning_with_an_oracle_heuristic():
    occ = np.zeros((2, 32, 32), bool)
    occ[:, 4:28, 15:17] = True
    s = np.array([[4.5, 16.5], [4.5, 6.5]])
    g = np.array([[27.5, 16.5], [27.5, 26.5]])
    opt = evaluate.optimal_costs(occ, s, g)
    assert np.all(np.isfinite(opt))
    oracle = np.stack([geometry.corridor(o, a, b, 0.1) for o, a, b in zip(occ, s, g, strict=True)])
    cfg = evaluate.EvalConfig(seeds=4, iterations=1500)
    key = jax.random.key(1)
    rrt = evaluate.planning_runs(occ, s, g, None, opt, "rrt_star", cfg, key)
    hr = evaluate.planning_runs(occ, s, g, oracle.astype(np.float32), opt, "hrrt_star", cfg, key)
    for r in (rrt, hr):
        assert r["first_iter"].shape == r["hit_1.05"].shape == (4, 2)
        ok = r["success"]
        assert ok.mean() > 0.5 and np.all(np.isfinite(r["first_iter"][ok]))
        assert np.all((r["final_cost"] >= opt - 1e-3)[ok])  # never below the exact optimum
        assert np.all(r["hit_1.01"] >= r["hit_1.05"]) and np.all(r["hit_1.05"] >= r["hit_1.1"])
        assert np.all(r["hit_1.1"] >= r["first_iter"])
    # the narrow corridor round the wall is where the optimum lies: sampling it is faster
    assert np.median(hr["hit_1.05"]) < np.median(rrt["hit_1.05"])


def test_ompl_runs_on_the_oracle_problems():
    pytest.importorskip("ompl")
    occ = np.zeros((2, 32, 32), bool)
    occ[:, 4:28, 15:17] = True
    s = np.array([[4.5, 16.5], [4.5, 6.5]])
    g = np.array([[27.5, 16.5], [27.5, 26.5]])
    opt = evaluate.optimal_costs(occ, s, g)
    cfg = evaluate.EvalConfig(seeds=2, iterations=1000, ompl_record_every=20)
    r = evaluate.ompl_runs(occ, s, g, opt, cfg, seed=3)
    assert r["first_iter"].shape == r["hit_1.05"].shape == r["success"].shape == (2, 2)
    ok = r["success"]
    assert ok.all() and np.all(r["final_cost"] >= opt - 1e-3)  # never below the optimum
    hit = r["hit_1.05"]
    assert np.all(hit >= r["first_iter"]) and np.all(hit[np.isfinite(hit)] % 20 == 0)
    assert np.all(r["hit_1.01"] >= r["hit_1.05"])


def test_spread_over_maps_and_gain_ratio():
    ids = np.array([0, 0, 0, 1, 1, 2])
    assert spread_over_maps(ids, 4).tolist() == [0, 3, 5, 1]  # firsts, then seconds
    assert sorted(spread_over_maps(ids, 99).tolist()) == list(range(6))
    assert evaluate.gain_ratio(3.0, 2.0) == 1.5
    assert evaluate.gain_ratio(None, 2.0) is None and evaluate.gain_ratio(3.0, None) is None
    assert evaluate.gain_ratio(np.inf, 2.0) == np.inf



def test_eval_config_is_checked():
    with pytest.raises(ValueError, match="EvalConfig.iterations=250"):
        evaluate.EvalConfig(iterations=250)
    with pytest.raises(ValueError, match="must hold 1.05"):
        evaluate.EvalConfig(target_ratios=(1.01, 1.1))


def test_an_empty_set_has_no_speedup():
    sp = stats.speedup(np.zeros((4, 0)), np.zeros((4, 0)), 100, np.random.default_rng(0))
    assert sp["median"] is None and sp["problems"] == 0 and sp["success_new"] is None


def test_mpd_sample_has_no_layout_twice(tmp_path):
    from pathlib import Path

    from rgm_jax import data, eval_suite

    mpd = Path(__file__).resolve().parents[2] / "shared" / "data" / "mpd"
    if not (mpd / "alternating_gaps.npz").exists():
        pytest.skip(f"{mpd}: the MPD maps are not on this machine")
    (tmp_path / "alternating_gaps.npz").symlink_to(mpd / "alternating_gaps.npz")
    s = eval_suite.mpd_sets(tmp_path, 32, jax.random.key(0))["mpd/alternating_gaps"]
    hashes = [data.layout_hash(o) for o in s["occ"]]
    assert len(hashes) == len(set(hashes)) == 18  # the file's 100 test maps hold 18 layouts
    assert s["oracle"].shape == (18, 64, 64) and s["oracle"].max() == 1.0
