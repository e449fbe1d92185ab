"""Heuristic metrics by hand, the speedup statistic, and planning runs with an oracle."""

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgm_jax import encodings, evaluate, geometry, timing
from rgm_jax.data import mapio
from rgm_jax.evaluate import stats
from rgm_jax.evaluate.results import Runs, Scores, SetResult
from rgm_jax.evaluate.suite import spread_over_maps
from rgm_jax.io_utils import to_json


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
    assert m.safe[0] and m.connected[0] and m.mass_on_obstacles[0] == 0
    assert m.area_ratio[0] == pytest.approx(12 / 58)
    broken = h.copy()
    broken[0, 0, 3] = 0.0
    assert not evaluate.heuristic_metrics(broken, occ, s, g).connected[0]
    through = broken.copy()
    through[0, 4, 2:7] = 0.8  # a straight line through the wall, the way round broken
    mt = evaluate.heuristic_metrics(through, occ, s, g)
    assert not mt.safe[0]
    assert not mt.connected[0]  # obstacle cells never join a chain
    assert mt.mass_on_obstacles[0] == pytest.approx(0.8 / (11 + 5 * 0.8))
    gt = np.zeros_like(h)
    gt[0, 0, 0:8] = 1.0  # 8 cells, 6 shared with H (12 cells)
    mg = evaluate.heuristic_metrics(h, occ, s, g, gt)
    assert mg.iou[0] == pytest.approx(6 / 14) and mg.dice[0] == pytest.approx(12 / 20)
    with pytest.raises(ValueError, match="must be equal"):
        evaluate.heuristic_metrics(h[:, :4], occ, s, g)


def test_speedup_statistic():
    rng = np.random.default_rng(0)
    new = rng.uniform(100, 1000, (16, 40))
    key, T = jax.random.key(0), 4000
    sp = evaluate.speedup(3 * new, new, key, T)
    assert sp.median == pytest.approx(3) and sp.ci95 == pytest.approx([3, 3])
    assert sp.problems == 40 and sp.maps == 40 and sp.runs == 640
    base = new * rng.uniform(1, 3.9, (1, 40))
    sp = evaluate.speedup(base, new, key, T)
    assert sp.ci95[0] <= sp.median <= sp.ci95[1] and 1 < sp.median < 3.9
    # censored at the budget, not infinite: every problem counts, with its success beside it
    never = np.full((16, 40), np.inf)
    sp = evaluate.speedup(never, never, key, T)
    assert sp.median == 1 and sp.problems == 40 and sp.success_base == 0
    sp = evaluate.speedup(never, new, key, T)
    assert np.isfinite(sp.median) and sp.median == pytest.approx(
        np.median(T / new.mean(0)))
    assert sp.success_base == 0 and sp.success_new == 1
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
    assert one_map.maps == 1 and one_map.ci95[0] == one_map.ci95[1] == one_map.median
    many = stats.speedup(base, new, 4000, np.random.default_rng(0))
    assert many.ci95[0] < many.median < many.ci95[1]
    # pairs are kept: run k of both methods is resampled together, so two methods with the
    # same runs give exactly 1 in every resample
    twin = rng.uniform(100, 500, (8, 30))
    exact = stats.speedup(twin, twin.copy(), 4000, np.random.default_rng(0))
    assert exact.ci95 == (1.0, 1.0) and exact.median == 1.0



def test_seeded_speedups_hold_the_spread_between_training_seeds():
    """Two training seeds of one method, one twice as fast as the other, on runs without
    noise: the point is the baseline over the seeds' mean, and the three-level interval spans
    the two seeds' own speedups (a draw of seeds is {0, 0}, {0, 1} or {1, 1}); with one seed
    the point is ``speedup``'s median; a twin of a method is level with it in every draw."""
    rng = np.random.default_rng(2)
    base = np.tile(rng.uniform(800, 1200, (1, 60)), (4, 1))
    fast, slow = base / 4, base / 2
    out, pairs = stats.seeded_speedups(
        base, {"x": np.stack([fast, slow]), "one": fast[None], "twin": np.stack([fast, slow])},
        6000, np.random.default_rng(0), map_id_B=np.repeat(np.arange(30), 2), n_boot=400)
    x = out["x"]
    assert x.median == pytest.approx(1 / ((1 / 4 + 1 / 2) / 2))
    assert x.ci95[0] == pytest.approx(2.0) and x.ci95[1] == pytest.approx(4.0)
    assert x.runs == 2 * 4 * 60 and x.maps == 30 and x.success_new == 1.0
    one = stats.speedup(base, fast, 6000, np.random.default_rng(0))
    assert out["one"].median == one.median == pytest.approx(4.0)
    assert out["one"].ci95 == pytest.approx((4.0, 4.0))
    p = pairs[("one", "x")]
    assert p["ratio"] == pytest.approx(4.0 / x.median) and p["ci95"][0] == pytest.approx(1.0)
    assert p["ci95"][1] > 1.5
    assert pairs[("x", "one")]["log_ratio"] == pytest.approx(np.log(x.median) / np.log(4.0))
    assert pairs[("x", "twin")]["ratio"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="expected"):
        stats.seeded_speedups(base, {"x": fast}, 6000, np.random.default_rng(0))

def test_map_ids_name_layouts():
    occ = np.zeros((4, 8, 8), bool)
    occ[1, 2, 2] = occ[3, 2, 2] = True
    ids = evaluate.map_ids(occ)
    assert ids[0] == ids[2] and ids[1] == ids[3] and ids[0] != ids[1]


@pytest.mark.slow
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
        assert r.first_iter.shape == r.near_optimal.shape == (4, 2)
        ok = r.success
        assert ok.mean() > 0.5 and np.all(np.isfinite(r.first_iter[ok]))
        assert np.all((r.first_cost >= opt - 1e-3)[ok])  # never below the exact optimum
        # runs stop within 5 % (the default): what they did not run to see is nan, not filled
        stopped = r.iters_run < cfg.iterations
        assert stopped.any() and np.all(r.iters_run[stopped] == r.near_optimal[stopped])
        assert np.all((np.isinf(r.near_optimal) | (r.near_optimal == cfg.iterations))[~stopped])
        assert np.isnan(r.final_cost[stopped]).all() and not np.isnan(r.final_cost[~stopped]).any()
        tight = r.hit_at(1.01)
        assert np.all(np.isnan(tight) | (tight == r.near_optimal)) and np.isnan(tight).any()
        assert np.all(r.near_optimal >= r.hit_at(1.1)) and np.all(r.hit_at(1.1) >= r.first_iter)
        assert r.iter_s.shape == (2,) and np.all(r.iter_s > 0)
    # the narrow corridor round the wall is where the optimum lies: sampling it is faster
    assert np.median(hr.near_optimal) < np.median(rrt.near_optimal)


def test_ompl_runs_on_the_oracle_problems():
    pytest.importorskip("ompl")
    occ = np.zeros((2, 32, 32), bool)
    occ[:, 4:28, 15:17] = True
    s = np.array([[4.5, 16.5], [4.5, 6.5]])
    g = np.array([[27.5, 16.5], [27.5, 26.5]])
    opt = evaluate.optimal_costs(occ, s, g)
    cfg = evaluate.EvalConfig(seeds=2, iterations=1000, ompl_record_every=20)
    r = evaluate.ompl_runs(occ, s, g, opt, cfg, seed=3)
    assert r.first_iter.shape == r.near_optimal.shape == r.success.shape == (2, 2)
    ok = r.success
    assert ok.all() and np.all(r.final_cost >= opt - 1e-3)  # never below the optimum
    hit = r.near_optimal
    assert np.all(hit >= r.first_iter) and np.all(hit[np.isfinite(hit)] % 20 == 0)
    assert np.all(r.hit_at(1.01) >= r.near_optimal)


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
    for bad in (-1, 2.0, True):
        with pytest.raises(ValueError, match="EvalConfig.fallback_after=.*None or an int"):
            evaluate.EvalConfig(fallback_after=bad)
    # not bounded by the budget: a fallback after the last iteration is no fallback
    assert evaluate.EvalConfig(iterations=1000, fallback_after=5000).fallback_after == 5000


@pytest.fixture
def eval_config_built(monkeypatch):
    """``built(checkpoint, *flags)``: the ``EvalConfig`` that ``rgm-jax eval --checkpoint
    CHECKPOINT --maps m FLAGS`` hands the evaluation (no model loaded, nothing planned)."""
    from types import SimpleNamespace

    from rgm_jax import cli
    from rgm_jax.evaluate import suite as eval_suite
    from rgm_jax.train import checkpoint

    class Built(Exception):
        pass

    def run(state, sets, cfg, **kw):
        raise Built(cfg)

    monkeypatch.setattr(checkpoint, "load", lambda path: (
        SimpleNamespace(config=SimpleNamespace(size=64)), {}))
    monkeypatch.setattr(checkpoint, "disk_radius", lambda meta: 2.0)
    monkeypatch.setattr(eval_suite, "folder_sets", lambda *a, **kw: {"set": None})
    monkeypatch.setattr(eval_suite, "run", run)

    def built(ckpt, *extra):
        with pytest.raises(Built) as e:
            cli.cmd_eval(cli.build_parser().parse_args(
                ["eval", "--checkpoint", str(ckpt), "--maps", "m", "--out", "o", *extra]))
        return e.value.args[0]

    return built


def test_fallback_after_reaches_the_planner_and_the_report(eval_config_built):
    """``rgm-jax eval --fallback-after N``: EvalConfig's (None) unless given, every planner
    config of the evaluation, and eval.md's first line says so where it is set."""
    from rgm_jax.evaluate import report as eval_report
    from rgm_jax.evaluate.results import EvalSummary

    built = [eval_config_built("c"), eval_config_built("c", "--fallback-after", "500")]
    assert built[0] == evaluate.EvalConfig()  # the flags' defaults are the config's
    assert built[1] == dataclasses.replace(built[0], fallback_after=500)
    for alg in ("hrrt_star", "hrrt_star_informed"):
        assert evaluate.planner_config(alg, built[1]).fallback_after == 500
        assert evaluate.planner_config(alg, built[0]).fallback_after is None
    T = 1000
    summ = evaluate.summarise(_set_result(np.random.default_rng(1), 5), jax.random.key(0),
                              evaluate.EvalConfig(iterations=T, n_boot=50))
    first = [eval_report.markdown(EvalSummary(
        config=evaluate.EvalConfig(iterations=T, fallback_after=f), groups={"g": summ},
        families={"f": summ})).splitlines()[0] for f in (None, 500)]
    assert "fallback" not in first[0] and "by iteration 500" in first[1]


def test_a_checkpoints_sampling_rule_fills_the_flags_left_out(eval_config_built, tmp_path):
    """``sampling.json`` beside a checkpoint: ``rgm-jax eval`` takes its fields where no flag
    is given (a flag wins, ``--fallback-after never`` is no fallback); a bad rule is named."""
    from rgm_jax.train import checkpoint

    def built(*extra):
        return eval_config_built(tmp_path, *extra)

    assert checkpoint.sampling_rule(tmp_path) == {} and built() == evaluate.EvalConfig()
    (tmp_path / "sampling.json").write_text(json.dumps(
        dict(heuristic_prob=0.6, fallback_after=500, source="chosen on validation")))
    assert checkpoint.sampling_rule(tmp_path) == dict(heuristic_prob=0.6, fallback_after=500)
    assert built() == evaluate.EvalConfig(heuristic_prob=0.6, fallback_after=500)
    assert built("--heuristic-prob", "0.3", "--fallback-after", "never") == evaluate.EvalConfig(
        heuristic_prob=0.3)
    for bad, why in ((dict(heuristic_prob="high"), "heuristic_prob='high' is not"),
                     (dict(fallback_after=True), "fallback_after=True is not"),
                     (dict(prob=0.6), "unknown field 'prob'"), ([0.6], "expected an object")):
        (tmp_path / "sampling.json").write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=f"sampling.json: .*{why}"):
            checkpoint.sampling_rule(tmp_path)


def test_an_empty_set_has_no_speedup():
    sp = stats.speedup(np.zeros((4, 0)), np.zeros((4, 0)), 100, np.random.default_rng(0))
    assert sp.median is None and sp.problems == 0 and sp.success_new is None


def test_mpd_sample_has_no_layout_twice(tmp_path):
    from pathlib import Path

    from rgm_jax.evaluate import suite as eval_suite

    mpd = Path(__file__).resolve().parents[2] / "shared" / "data" / "mpd"
    if not (mpd / "alternating_gaps.npz").exists():
        pytest.skip(f"{mpd}: the MPD maps are not on this machine")
    (tmp_path / "alternating_gaps.npz").symlink_to(mpd / "alternating_gaps.npz")
    s = eval_suite.mpd_sets(tmp_path, 32, jax.random.key(0))["mpd/alternating_gaps"]
    hashes = [encodings.layout_hash(o) for o in s.occ]
    assert len(hashes) == len(set(hashes)) == 18  # the file's 100 test maps hold 18 layouts
    assert s.oracle.shape == (18, 64, 64) and s.oracle.max() == 1.0


def _runs(first_SxB, near_SxB, iter_s_B):
    S, B = first_SxB.shape
    hit = np.stack([near_SxB, near_SxB, first_SxB], -1)  # within 1 %, 5 %, 10 %
    return Runs(first_iter=first_SxB, first_cost=np.ones((S, B)), final_cost=np.ones((S, B)),
                success=np.ones((S, B), bool), hit=hit, iter_s=iter_s_B)


def _set_result(rng, B, S=3):
    sc = Scores(**{f: rng.uniform(size=B) for f in ("mass_on_obstacles", "area_ratio", "iou")},
                **{f: rng.uniform(size=B) > 0.5 for f in ("safe", "connected", "connected_8",
                                                          "safe_and_connected")})
    runs = {m: _runs(rng.uniform(1, 900, (S, B)), rng.uniform(100, 1100, (S, B)),
                     np.full(B, 1e-5)) for m in ("rrt_star", "hrrt_star")}
    return SetResult(scores=sc, opt_cost=rng.uniform(10, 50, B), map_id=np.arange(B) // 2,
                     runs=runs, infer_s=np.full(B, 1e-3), infer1_s=np.full(B, 2e-3))


def test_set_results_split_and_join_along_the_problem_axis():
    rng = np.random.default_rng(0)
    r = _set_result(rng, 6)
    a, b = r.take(np.arange(4)), r.take(np.arange(4, 6))
    j = SetResult.concat([a, b])
    leaves = lambda x: jax.tree.leaves(x)  # noqa: E731
    for x, y in zip(leaves(j.replace(map_id=r.map_id)), leaves(r), strict=True):
        np.testing.assert_array_equal(x, y)
    # map ids of two sets stay apart: a map of one set is not a map of the other
    assert len(np.unique(j.map_id)) == len(np.unique(a.map_id)) + len(np.unique(b.map_id))
    assert r.runs["hrrt_star"].take([1]).near_optimal.shape == (3, 1)
    with pytest.raises(ValueError, match="record"):
        r.runs["rrt_star"].hit_at(1.5)


def test_timing_adds_up_and_summaries_are_json():
    """Planner time to a target is the restricted mean x seconds per iteration; net time saved
    is RRT*'s less HRRT*'s less the model's batch-1 time (a hand computation)."""
    rng = np.random.default_rng(1)
    r = _set_result(rng, 5)
    T = 1000
    t = evaluate.timing_summary(r, T)
    rm = lambda x: stats.restricted_mean(x, T) * 1e-5  # noqa: E731
    rrt, hr = r.runs["rrt_star"], r.runs["hrrt_star"]
    want = rm(rrt.near_optimal) - rm(hr.near_optimal) - 2e-3
    assert t.net_saved_near_optimal_s == pytest.approx(want.mean())
    assert t.net_positive_near_optimal == pytest.approx((want > 0).mean())
    assert t.rrt_first_s == pytest.approx(rm(rrt.first_iter).mean())
    assert t.iteration_us == pytest.approx({"rrt_star": 10.0, "hrrt_star": 10.0})
    summ = evaluate.summarise(r, jax.random.key(0), evaluate.EvalConfig(iterations=T, n_boot=50))
    js = to_json(summ)
    assert json.loads(json.dumps(js, allow_nan=False)) == js
    assert js["near_optimal_speedup"] == js["methods"]["hrrt_star"]["near_optimal_speedup"]
    assert "first_solution_speedup" not in js["methods"]["rrt_star"]  # None fields left out
    assert js["maps"] == 3 and js["problems"] == 5 and js["runs"] == 15
    # the one encoding of every file: non-finite numbers are null (docs/formats.md)
    assert to_json({"a": np.inf, "b": -np.inf, "c": np.nan, "d": np.float32(2),
                    "e": np.arange(2)}) == {"a": None, "b": None, "c": None, "d": 2.0,
                                           "e": [0, 1]}


def test_wall_time_counts_each_heuristic_and_censors_at_the_budget():
    """Per run: min(iterations, budget) x seconds per iteration plus the heuristic's seconds
    (the model at batch 1 or batched, the corridor, nothing for the oracle); the lattice path
    takes its own seconds and reaches 5 % where its cost is within 5 % (hand computations);
    speedups carry the ratio of means beside the median of ratios."""
    from rgm_jax.evaluate.results import Solved

    rng = np.random.default_rng(3)
    B, S, T = 6, 4, 1000
    r = _set_result(rng, B, S)
    never = r.runs["rrt_star"].replace(first_iter=np.full((S, B), np.inf))
    runs = dict(r.runs, hrrt_star_oracle=never, hrrt_star_corridor=r.runs["hrrt_star"])
    lat_cost = r.opt_cost * np.array([1.0, 1.02, 1.049, 1.06, 1.2, np.inf])
    r = r.replace(runs=runs, corridor_s=np.full(B, 4e-3),
                  lattice=Solved(cost=lat_cost, seconds=np.full(B, 5e-4)))
    (fs, fok), (ns, nok) = evaluate.run_seconds(r, "hrrt_star", T)
    np.testing.assert_allclose(ns, np.minimum(r.runs["hrrt_star"].near_optimal, T) * 1e-5 + 2e-3)
    (fs_b, _), _ = evaluate.run_seconds(r, "hrrt_star", T, batched=True)
    np.testing.assert_allclose(fs - fs_b, 1e-3)  # batch 1 (2 ms) less batched (1 ms)
    (fs_c, _), _ = evaluate.run_seconds(r, "hrrt_star_corridor", T)
    np.testing.assert_allclose(fs_c - fs, 2e-3)  # the corridor's 4 ms for the model's 2 ms
    (fo, fook), _ = evaluate.run_seconds(r, "hrrt_star_oracle", T)
    np.testing.assert_allclose(fo, T * 1e-5)  # censored at the budget, no heuristic time
    assert not fook.any()
    (lf, lfok), (ln, lnok) = evaluate.run_seconds(r, "lattice_path", T)
    assert lf.shape == (S, B) and np.all(lf == 5e-4)
    np.testing.assert_array_equal(lnok[0], [True, True, True, False, False, False])
    np.testing.assert_array_equal(lfok[0], [True] * 5 + [False])

    cfg = evaluate.EvalConfig(iterations=T, n_boot=200)
    got = evaluate.wall_time(r, jax.random.key(0), cfg)
    rows = got["wall_time"]
    assert set(rows) == {"rrt_star", "hrrt_star", "hrrt_star/batched", "hrrt_star_oracle",
                         "hrrt_star_corridor", "lattice_path"}
    h = rows["hrrt_star"]
    assert h.heuristic_ms == pytest.approx(2.0) and rows["hrrt_star_oracle"].heuristic_ms == 0
    assert h.near_optimal.mean == pytest.approx(1e3 * ns.mean())
    assert h.near_optimal.median == pytest.approx(1e3 * np.median(ns.mean(0)))
    assert h.near_optimal.ci95[0] <= h.near_optimal.mean <= h.near_optimal.ci95[1]
    assert h.near_optimal.success == pytest.approx(nok.mean())
    (rf, _), (rn, _) = evaluate.run_seconds(r, "rrt_star", T)
    sp = h.near_optimal_speedup
    assert sp.median == pytest.approx(np.median(rn.mean(0) / ns.mean(0)))
    assert sp.ratio_of_means == pytest.approx(rn.mean() / ns.mean())
    assert sp.ratio_of_means_ci95[0] <= sp.ratio_of_means <= sp.ratio_of_means_ci95[1]
    assert rows["lattice_path"].near_optimal.success == pytest.approx(0.5)
    assert "near_optimal_speedup" not in to_json(rows["rrt_star"])
    # no informed runs: whether a learned method beats every classical one is not known
    assert set(got) == {"wall_time"}
    full = r.replace(runs=dict(r.runs, informed_rrt_star=r.runs["rrt_star"]))
    got = evaluate.wall_time(full, jax.random.key(0), cfg)
    near = {m: evaluate.run_seconds(full, m, T)[1] for m in evaluate.CLASSICAL}
    per = {m: t.mean(0) for m, (t, _) in near.items()}
    assert got["learned_wins_near_optimal"] == pytest.approx(
        np.mean(ns.mean(0) < np.minimum.reduce(list(per.values()))))
    # the fastest by mean of those that reach 5 % about as often as the best of them (the
    # lattice path, fastest here but within 5 % on half the problems, is not one)
    ok = {m: ok.mean() for m, (_, ok) in near.items()}
    best = min((m for m in per if ok[m] >= max(ok.values()) - 0.02), key=lambda m: per[m].mean())
    assert best != "lattice_path" and per["lattice_path"].mean() < per[best].mean()
    assert got["best_classical"] == best
    vs = got["learned_vs_best_classical"]
    assert set(vs) == {"hrrt_star", "hrrt_star/batched"}
    assert vs["hrrt_star"].ratio_of_means == pytest.approx(per[best].mean() / ns.mean())
    every = got["learned_vs_classical"]
    assert set(every) == set(evaluate.CLASSICAL) and every[best] == vs
    assert every["lattice_path"]["hrrt_star"].ratio_of_means == pytest.approx(
        per["lattice_path"].mean() / ns.mean())
    # iterations: the ratio of means of restricted means beside the median of ratios
    it = evaluate.speedup(r.runs["rrt_star"].near_optimal, r.runs["hrrt_star"].near_optimal,
                          jax.random.key(0), T)
    assert it.ratio_of_means == pytest.approx(
        stats.restricted_mean(r.runs["rrt_star"].near_optimal, T).mean()
        / stats.restricted_mean(r.runs["hrrt_star"].near_optimal, T).mean())


def test_timed_leaves_compilation_out():
    """A first call's compile, which dwarfs its run, is what ``timed`` leaves out: its run
    time plus the compile it reports is the call's wall time, and the run is a small part."""
    import time

    f = jax.jit(lambda x: jnp.cumsum(jnp.sin(x) @ x.T, axis=0))
    x = jnp.ones((96, 96))
    t0 = time.perf_counter()
    _, run1, comp1 = timing.timed(f, x)
    wall1 = time.perf_counter() - t0
    _, run2, comp2 = timing.timed(f, x)
    assert comp1 > 0 and comp2 == 0  # the second call compiles nothing
    assert run1 + comp1 == pytest.approx(wall1, rel=0.05, abs=2e-3)
    assert run1 < comp1 / 2, (run1, comp1)  # a 96 x 96 matmul runs in far less than it compiles
    assert 0 <= run2 < comp1 / 2


def _octile(occ, a, b):
    """The MovingAI optimal length between cells ``a`` and ``b`` (x, y): 8-connected moves,
    a diagonal only where both cells beside it are free (no corner cutting); Dijkstra."""
    import heapq

    H, W = occ.shape
    dist = {a: 0.0}
    heap = [(0.0, a)]
    while heap:
        d, (x, y) = heapq.heappop(heap)
        if (x, y) == b:
            return d
        if d > dist[(x, y)]:
            continue
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                nx, ny = x + dx, y + dy
                if (dx, dy) == (0, 0) or not (0 <= nx < W and 0 <= ny < H) or occ[ny, nx]:
                    continue
                if dx and dy and (occ[y, nx] or occ[ny, x]):
                    continue
                nd = d + (2 ** 0.5 if dx and dy else 1.0)
                if nd < dist.get((nx, ny), np.inf):
                    dist[(nx, ny)] = nd
                    heapq.heappush(heap, (nd, (nx, ny)))
    return np.inf


def _scen_folder(root, rows, maps):
    """``maps``: {file (under root): occ}; ``rows``: (bucket, map as named, start cell, goal
    cell) written as one version 1 .scen file with true octile lengths."""
    from rgm_jax.data import mapio

    for f, occ in maps.items():
        (root / f).parent.mkdir(parents=True, exist_ok=True)
        mapio.save_map(root / f, occ)
    lines = ["version 1"]
    for bucket, name, a, b in rows:
        occ = maps[next(f for f in maps if Path(f).name == Path(name).name)]
        H, W = occ.shape
        lines.append("\t".join(map(str, (bucket, name, W, H, *a, *b,
                                          f"{_octile(occ, a, b):.8f}"))))
    (root / "set.scen").write_text("\n".join(lines) + "\n")


def test_folder_sets_read_movingai_scenarios_of_any_shape(tmp_path):
    from rgm_jax.evaluate import suite as eval_suite

    room = np.zeros((24, 40), bool)  # not square: 24 rows, 40 columns
    room[4:24, 19:21] = True  # a wall open at the top
    small = np.zeros((16, 16), bool)
    small[8, 2:14] = True
    # room: ten scenarios in five buckets, named with a folder; small: named elsewhere, found
    # by its file name
    rows = [(k // 2, "maps/room.map", (2 + k, 20), (35, 3 + k)) for k in range(10)]
    rows += [(0, "other/small.map", (3, 3), (3, 12))]
    root = tmp_path / "bench"
    _scen_folder(root, rows, {"maps/room.map": room, "small.map": small})
    sets = eval_suite.folder_sets(root, 32, per_map=4)
    assert set(sets) == {"bench 16x16", "bench 24x40"}
    r = sets["bench 24x40"]
    assert r.occ.shape == (4, 24, 40) and r.oracle.shape == (4, 32, 32) and r.group == "bench"
    # four spread over the buckets: scenarios 0, 3, 6, 9 of the ten, sorted by bucket
    np.testing.assert_array_equal(r.start, [[2.5 + k, 20.5] for k in (0, 3, 6, 9)])
    np.testing.assert_array_equal(r.goal, [[35.5, 3.5 + k] for k in (0, 3, 6, 9)])
    want = [geometry.optimal_cost(room, s, g)[0] for s, g in zip(r.start, r.goal, strict=True)]
    np.testing.assert_allclose(r.opt_cost, want, rtol=1e-9)
    assert sets["bench 16x16"].occ.shape == (1, 16, 16)
    # a wrong octile length in the file: the optimum is longer than its bound, the line named
    text = (root / "set.scen").read_text().splitlines()
    f = text[1].split("\t")
    (root / "set.scen").write_text("\n".join([text[0], "\t".join(f[:-1] + ["5.0"])]) + "\n")
    with pytest.raises(ValueError, match=r"set.scen:2: the exact optimum .* octile length 5"):
        eval_suite.folder_sets(root, 32)


def test_the_movingai_example_reads_as_published():
    """examples/movingai (a real benchmark map, 65 wide and 81 high, and its 290 scenarios):
    every scenario fits the map, and the published lengths of one scenario a bucket are the
    octile lengths an independent search finds on the map as read (a transposed or misread
    map would not give them)."""
    root = Path(__file__).resolve().parents[1] / "examples" / "movingai"
    occ = mapio.load_map(root / "den312d.map")
    scs = mapio.load_scenarios(root / "den312d.map.scen")
    assert occ.shape == (81, 65) and (~occ).sum() == 2445 and len(scs) == 290
    for sc in scs:
        mapio.check_scenario(occ, sc, root / "den312d.map.scen")
    for sc in scs[::10]:
        cells = [tuple(int(v) for v in np.floor(p)) for p in (sc.start, sc.goal)]
        assert _octile(occ, *cells) == pytest.approx(sc.octile_length, abs=1e-6), sc.line


def test_folder_sets_name_bad_scenarios_and_skip_them_when_asked(tmp_path):
    from rgm_jax.evaluate import suite as eval_suite

    room = np.zeros((12, 20), bool)
    room[5, :] = True
    room[5, 18] = False
    rows = [(0, "room.map", (1, 1), (1, 10)), (0, "room.map", (3, 5), (1, 10)),
            (1, "gone.map", (1, 1), (2, 2))]
    root = tmp_path / "b"
    _scen_folder(root, rows[:2], {"room.map": room})
    with pytest.raises(ValueError, match=r"set.scen:3: start cell \(3, 5\) is blocked"):
        eval_suite.folder_sets(root, 32)
    text = (root / "set.scen").read_text()
    gone = "1\tgone.map\t20\t12\t1\t1\t2\t2\t1.41421356\n"
    (root / "set.scen").write_text(text + gone + gone.replace("\t2\t2\t", "\t3\t3\t"))
    with pytest.warns(UserWarning, match=r"3 bad entries.*set.scen:3") as w:
        sets = eval_suite.folder_sets(root, 32, skip_bad=True)
    # each entry naming the missing map is refused under its own line, not the first one's
    parts = str(w[0].message).split("; ")
    assert "set.scen:4 (gone.map)" in parts[1]
    assert "set.scen:5 (gone.map)" in parts[2] and "set.scen:4" not in parts[2], parts[2]
    assert sets["b"].occ.shape == (1, 12, 20)
    (root / "problems.json").write_text("[]")
    with pytest.raises(ValueError, match="problems.json and .scen files"):
        eval_suite.folder_sets(root, 32)


def test_model_points_scale_each_axis_of_a_map_of_any_shape():

    p = np.array([[40.0, 24.0], [20.0, 12.0], [10.0, 18.0]])  # on a 24-row, 40-column map
    np.testing.assert_allclose(encodings.model_points(p, (24, 40), 32),
                               [[32.0, 32.0], [16.0, 16.0], [8.0, 24.0]])
    np.testing.assert_array_equal(encodings.model_points(p, (32, 32), 32), p)
