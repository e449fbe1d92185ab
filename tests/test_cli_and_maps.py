"""Map files in and out, and ``rgm-jax plan`` end to end on a small map."""

import dataclasses
import json

import numpy as np
import pytest

from rgm_jax import cli, geometry
from rgm_jax.cli import main
from rgm_jax.data import mapio


@pytest.fixture()
def occ():
    rng = np.random.default_rng(0)
    o = rng.random((12, 20)) < 0.3
    o[1, 1] = o[10, 18] = False
    return o


@pytest.mark.parametrize("suffix", [".png", ".map", ".npy"])
def test_map_round_trip(tmp_path, occ, suffix):
    p = tmp_path / f"m{suffix}"
    mapio.save_map(p, occ)
    np.testing.assert_array_equal(mapio.load_map(p), occ)


def test_npz_and_01_arrays(tmp_path, occ):
    np.savez(tmp_path / "m.npz", grid=occ.astype(np.uint8))
    np.testing.assert_array_equal(mapio.load_map(tmp_path / "m.npz"), occ)
    np.testing.assert_array_equal(mapio.load_map(tmp_path / "m.npz", key="grid"), occ)


def test_bad_map_files_are_named(tmp_path, occ):
    from PIL import Image

    grey = tmp_path / "grey.png"
    Image.fromarray(np.full((8, 8), 128, np.uint8)).save(grey)
    with pytest.raises(mapio.MapFormatError, match="grey.png.*grey"):
        mapio.load_map(grey)
    full = tmp_path / "full.npy"
    np.save(full, np.ones((4, 4), bool))
    with pytest.raises(mapio.MapFormatError, match="full.npy.*every cell"):
        mapio.load_map(full)
    vals = tmp_path / "vals.npy"
    np.save(vals, np.array([[0, 2], [1, 0]]))
    with pytest.raises(mapio.MapFormatError, match="vals.npy.*0/1"):
        mapio.load_map(vals)
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 3\nwidth 3\nmap\n...\n.X.\n...\n")
    with pytest.raises(mapio.MapFormatError, match="bad.map.*'X'"):
        mapio.load_map(bad)
    short = tmp_path / "short.map"
    short.write_text("type octile\nheight 3\nwidth 3\nmap\n...\n")
    with pytest.raises(mapio.MapFormatError, match="short.map.*3 rows"):
        mapio.load_map(short)
    trunc = tmp_path / "trunc.npy"
    trunc.write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(mapio.MapFormatError, match="trunc.npy"):
        mapio.load_map(trunc)
    with pytest.raises(FileNotFoundError, match="nope.png"):
        mapio.load_map(tmp_path / "nope.png")


# A version 1 scenario file as MovingAI publishes them (tab-separated, cells from the top left)
SCEN = ("version 1\n"
        "0\tmaps/m.map\t20\t12\t1\t1\t18\t10\t20.72792206\n"
        "3\tmaps/m.map\t20\t12\t18\t10\t1\t1\t20.72792206\n")


def test_scenarios_read_as_published_and_round_trip(tmp_path, occ):
    f = tmp_path / "m.map.scen"
    f.write_text(SCEN)
    a, b = mapio.load_scenarios(f)
    assert (a.map, a.bucket, a.width, a.height, a.line) == ("maps/m.map", 0, 20, 12, 2)
    assert a.start == (1.5, 1.5) and a.goal == (18.5, 10.5)  # cell centres, (x, y)
    assert b.bucket == 3 and b.start == a.goal and b.octile_length == pytest.approx(20.72792206)
    for sc in (a, b):
        mapio.check_scenario(occ, sc, f)
    mapio.save_scenarios(tmp_path / "again.scen", [a, b])
    again = mapio.load_scenarios(tmp_path / "again.scen")
    assert [dataclasses.replace(x, line=0) for x in again] == [
        dataclasses.replace(x, line=0) for x in (a, b)]
    # version 0: no header, no size
    (tmp_path / "v0.scen").write_text("0 m.map 1 1 18 10 19.0\n")
    (c,) = mapio.load_scenarios(tmp_path / "v0.scen")
    assert (c.width, c.height, c.start, c.line) == (None, None, (1.5, 1.5), 1)


@pytest.mark.parametrize("body, match", [
    ("version 2\n", r"s.scen:1: unknown scenario version"),
    ("version 1\n0\tm.map\t20\t12\t1\t1\t18\t10\n", r"s.scen:2: 8 fields.*9"),
    ("version 1\n\n0\tm.map\t20\t12\t1\tx\t18\t10\t3.0\n", r"s.scen:3: .*integers"),
    ("version 1\n0\tm.map\t20\t12\t20\t1\t18\t10\t3.0\n", r"s.scen:2: start cell \(20, 1\)"),
    ("version 1\n0\tm.map\t20\t12\t1\t1\t-1\t10\t3.0\n", r"s.scen:2: goal cell"),
    ("version 1\n0\tm.map\t20\t12\t1\t1\t18\t10\tnan\n", r"s.scen:2: optimal length"),
])
def test_bad_scenario_files_are_named_with_their_line(tmp_path, body, match):
    (tmp_path / "s.scen").write_text(body)
    with pytest.raises(mapio.ScenarioFormatError, match=match):
        mapio.load_scenarios(tmp_path / "s.scen")


def test_a_scenario_that_does_not_fit_its_map_is_named(tmp_path, occ):
    f = tmp_path / "m.map.scen"
    f.write_text(SCEN)
    a, _ = mapio.load_scenarios(f)
    with pytest.raises(mapio.ScenarioFormatError, match=r"m.map.scen:2: .*20 x 12, the map "
                                                        r"is 12 x 20"):
        mapio.check_scenario(occ.T.copy(), a, f)
    blocked = occ.copy()
    blocked[10, 18] = True
    with pytest.raises(mapio.ScenarioFormatError, match=r":2: goal cell \(18, 10\) is blocked"):
        mapio.check_scenario(blocked, a, f)


def test_cli_defaults_are_the_configs_defaults():
    """A flag that fills a config field defaults to that field's default: the CLI keeps no
    default of its own (``plan --max-nodes``, iterations + 1, is the one documented
    exception; flags that fall through as None leave the config's default in place, or a
    checkpoint's sampling rule)."""
    from rgm_jax.evaluate import EvalConfig
    from rgm_jax.planner import PlannerConfig

    parser = cli.build_parser()
    plan = parser.parse_args(["plan", "--map", "m", "--start", "1,1", "--goal", "2,2",
                              "--out", "o"])
    ev = parser.parse_args(["eval", "--checkpoint", "c", "--out", "o"])
    P, E = PlannerConfig(), EvalConfig()
    for field in ("iterations", "step", "goal_radius", "record_every"):
        assert getattr(plan, field) == getattr(P, field), field
    for field in ("seeds", "iterations", "seed", "ompl_problems"):
        assert getattr(ev, field) == getattr(E, field), field
    # left out, these take the config's (or a checkpoint's sampling rule: test_evaluate.py)
    assert plan.max_nodes is None and ev.step is None and ev.goal_radius is None
    assert plan.heuristic_prob is plan.fallback_after is None
    assert ev.heuristic_prob is ev.heuristic_mode is ev.fallback_after is None


def test_plan_command_writes_a_valid_result(tmp_path, capsys):
    occ = np.random.default_rng(1).random((12, 20)) < 0.15
    occ[1, 1] = occ[10, 18] = False
    assert np.isfinite(geometry.optimal_cost(occ, (1.5, 1.5), (18.5, 10.5))[0])
    m = tmp_path / "m.map"
    mapio.save_map(m, occ)
    out = tmp_path / "out"
    rc = main(["plan", "--map", str(m), "--start", "1.5,1.5", "--goal", "18.5,10.5",
               "--iterations", "2000", "--step", "3", "--out", str(out), "--optimal"])
    assert rc == 0
    res = json.loads((out / "result.json").read_text())
    assert (out / "plan.png").stat().st_size > 1000
    assert "result.json" in capsys.readouterr().out
    assert res["success"]
    path = np.array(res["path"])
    assert geometry.segments_free_np(occ, path[:-1], path[1:]).all()
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    assert length == pytest.approx(res["cost"], rel=1e-4)
    assert res["cost"] >= res["optimal_cost"] - 1e-6
    assert 1 <= res["first_solution_iter"] <= res["iterations"] == 2000
    assert res["nodes"] > 1


# (what is wrong, arguments after the command, a piece of the one-line answer)
BAD = [
    ("missing map", ["plan", "--map", "{d}/missing.png", "--start", "1,1", "--goal", "2,2"],
     "missing.png: no such map file"),
    ("not an image", ["plan", "--map", "{d}/junk.png", "--start", "1,1", "--goal", "2,2"],
     "junk.png: not a readable image"),
    ("empty .map", ["plan", "--map", "{d}/empty.map", "--start", "1,1", "--goal", "2,2"],
     "empty.map: MovingAI header"),
    ("all obstacle", ["plan", "--map", "{d}/full.npy", "--start", "1.5,1.5", "--goal", "5,5"],
     "full.npy: every cell is an obstacle"),
    ("goal off the map", ["plan", "--map", "{d}/m.npy", "--start", "1.5,1.5", "--goal", "40,3"],
     "goal_Bx2[0] = [40.0, 3.0] lies outside the 20 x 12 map"),
    ("start off the map", ["plan", "--map", "{d}/m.npy", "--start=-1,1", "--goal", "1.5,1.5"],
     "start_Bx2[0] = [-1.0, 1.0] lies outside"),
    ("start in an obstacle", ["plan", "--map", "{d}/m.npy", "--start", "{wall}", "--goal",
                              "1.5,1.5"], "lies in an obstacle cell"),
    ("start equals goal", ["plan", "--map", "{d}/m.npy", "--start", "1.5,1.5", "--goal",
                           "1.5,1.5"], "equals --goal"),
    ("a 3-D heuristic", ["plan", "--map", "{d}/m.npy", "--start", "1.5,1.5", "--goal",
                         "18.5,10.5", "--heuristic", "{d}/h3.npy"], "must be 2-D"),
    ("no checkpoint", ["plan", "--map", "{d}/m.npy", "--start", "1.5,1.5", "--goal",
                       "18.5,10.5", "--run", "{d}"], "no orbax checkpoint steps"),
    ("bad planner setting", ["plan", "--map", "{d}/m.npy", "--start", "1.5,1.5", "--goal",
                             "18.5,10.5", "--iterations", "0"], "iterations=0"),
    ("unknown preset", ["train", "--preset", "huge", "--data", "{d}", "--out", "{d}/r"],
     "invalid choice: 'huge'"),
    ("not a number", ["plan", "--map", "{d}/m.npy", "--start", "a,b", "--goal", "1,1"],
     "expected X,Y"),
]


@pytest.mark.parametrize("what,args,answer", BAD, ids=[b[0] for b in BAD])
def test_bad_input_answers_in_one_line(tmp_path, occ, capsys, what, args, answer):
    np.save(tmp_path / "m.npy", occ)
    np.save(tmp_path / "full.npy", np.ones((8, 8), bool))
    np.save(tmp_path / "h3.npy", np.zeros((2, 12, 20), np.float32))
    (tmp_path / "junk.png").write_bytes(b"not a png")
    (tmp_path / "empty.map").write_text("")
    r, c = np.argwhere(occ)[0]
    fill = lambda a: a.format(d=tmp_path, wall=f"{c + 0.5},{r + 0.5}")  # noqa: E731
    argv = [fill(a) for a in args] + (["--out", str(tmp_path / "o")] if args[0] == "plan"
                                      else [])
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own checks exit from inside parse_args
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2, what
    assert answer in err and err.count("\n") == 1, err  # one line, no traceback
    assert not (tmp_path / "o" / "result.json").exists()



def test_bench_planner_runs_the_checkout_script(tmp_path, monkeypatch, capsys):
    """``rgm-jax bench planner`` is a thin door to experiments/bench_planner.py of a checkout:
    it hands its arguments on, and without a checkout says which file is missing."""
    from rgm_jax import cli

    assert (cli.CHECKOUT / "experiments" / "bench_planner.py").is_file()  # this checkout's
    monkeypatch.setattr(cli, "CHECKOUT", tmp_path)
    rc = main(["bench", "planner", "--quick", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    assert str(tmp_path / "experiments" / "bench_planner.py") in err and "checkout" in err
    (tmp_path / "experiments").mkdir()
    (tmp_path / "experiments" / "bench_planner.py").write_text(
        "import json, sys\n"
        "def main(argv):\n"
        f"    open({str(tmp_path / 'argv.json')!r}, 'w').write(json.dumps(argv))\n"
    )
    assert main(["bench", "planner", "--quick", "--seed", "3", "--out", "d"]) == 0
    assert json.loads((tmp_path / "argv.json").read_text()) == [
        "--out", "d", "--seed", "3", "--quick"]
