"""Map files in and out, and ``rgm-jax plan`` end to end on a small map."""

import json

import numpy as np
import pytest

from rgm_jax import geometry, mapio
from rgm_jax.cli import main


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


def test_plan_command_reports_bad_input(tmp_path, occ, capsys):
    m = tmp_path / "m.npy"
    np.save(m, occ)
    rc = main(["plan", "--map", str(m), "--start", "1.5,1.5", "--goal", "40,3",
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "goal_Bx2[0] = [40.0, 3.0] lies outside the 20 x 12 map" in err
    assert not (tmp_path / "o" / "result.json").exists()
    rc = main(["plan", "--map", str(tmp_path / "missing.png"), "--start", "1,1", "--goal", "2,2",
               "--out", str(tmp_path / "o")])
    assert rc == 2 and "missing.png: no such map file" in capsys.readouterr().err
