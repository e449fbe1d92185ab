"""Heuristic metrics by hand, the speedup statistic, and planning runs with an oracle."""

import jax
import numpy as np
import pytest

from rgm_jax import evaluate, geometry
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
    key = jax.random.key(0)
    sp = evaluate.speedup(3 * new, new, key)
    assert sp["median"] == pytest.approx(3) and sp["ci95"] == pytest.approx([3, 3])
    assert sp["problems"] == 40
    base = new * rng.uniform(1, 5, (1, 40))
    sp = evaluate.speedup(base, new, key)
    assert sp["ci95"][0] <= sp["median"] <= sp["ci95"][1] and 1 < sp["median"] < 5
    never = np.full((16, 40), np.inf)
    assert evaluate.speedup(never, never, key)["problems"] == 0  # neither reached: left out
    assert evaluate.speedup(never, new, key)["median"] == np.inf  # only HRRT* reached it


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
