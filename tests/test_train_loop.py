"""The training run on the tiny preset: resume bit for bit, NaN stop, mismatched data, CLI."""

import dataclasses
import json
import shutil

import jax
import numpy as np
import pytest

from rgm_jax import data
from rgm_jax.cli import main
from rgm_jax.train import checkpoint
from rgm_jax.train import loop as train_loop


def test_run_writes_its_files(full_run, run_files, tiny):
    out, res = full_run
    assert res["step"] == 6 and int(res["state"].step) == 6
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["model"] == tiny.model.to_json() and cfg["run"]["steps"] == 6
    assert [r["step"] for r in run_files.lines(out / "metrics.jsonl")] == list(range(1, 7))
    ev = run_files.lines(out / "metrics.jsonl", "eval")
    assert [r["step"] for r in ev] == [3, 6] and len(ev[-1]["iou_t"]) == tiny.model.T
    assert all(0 <= v <= 1 for v in ev[-1]["iou_t"] + ev[-1]["recall_t"])
    assert (out / "figures" / "step_000006.png").read_bytes()[:4] == b"\x89PNG"
    with checkpoint.Checkpoints(out / "checkpoints") as ck:
        assert ck.steps() == [3, 6]
    loaded, meta = checkpoint.load(out)
    assert loaded.config == tiny.model and meta["step"] == 6
    assert all(np.array_equal(a, b) for a, b in zip(run_files.leaves(loaded),
                                                    run_files.leaves(res["state"]), strict=True))


@pytest.mark.slow
def test_a_checkpoint_without_optimizer_state_loads_the_same_model(full_run, tmp_path):
    st = full_run[1]["state"]
    ship = checkpoint.export(full_run[0], tmp_path / "ship")
    assert (ship / "config.json").exists() and (ship / "metrics.jsonl").exists()
    with pytest.raises(FileExistsError):
        checkpoint.export(full_run[0], ship)
    got, meta = checkpoint.load(ship)
    assert meta["optimizer"] is False and int(got.step) == 6
    assert jax.tree.structure(got) == jax.tree.structure(st)
    same = ("g_params", "g_stats", "d1_params", "d2_params", "hyper")
    for name in same:
        for a, b in zip(jax.tree.leaves(getattr(got, name)), jax.tree.leaves(getattr(st, name)),
                        strict=True):
            np.testing.assert_array_equal(a, b, err_msg=name)
    assert all(not np.asarray(x).any() for x in jax.tree.leaves(got.g_opt))  # fresh moments
    full = sum(p.stat().st_size for p in (full_run[0] / "checkpoints" / "6").rglob("*")
               if p.is_file())
    slim = sum(p.stat().st_size for p in (ship / "6").rglob("*") if p.is_file())
    assert slim < 0.6 * full
    # recomputed statistics: the same params, new statistics, and the meta says how
    tf = train_loop.recomputed_stats(full_run[0], 2)
    rc, meta = checkpoint.load(checkpoint.export(full_run[0], tmp_path / "rc", transform=tf))
    assert meta["recomputed_stats"] == {"batches": 2, "batch_size": 4}
    for a, b in zip(jax.tree.leaves(rc.g_params), jax.tree.leaves(st.g_params), strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in zip(
        jax.tree.leaves(rc.g_stats), jax.tree.leaves(st.g_stats), strict=True))


def test_resume_repeats_the_uninterrupted_run_bit_for_bit(dataset, full_run, tmp_path, run_files,
                                                           tiny):
    full, res = full_run
    out = tmp_path / "resumed"
    train_loop.fit(dataclasses.replace(tiny.run, steps=4), tiny.model, tiny.hyper, dataset, out,
                   progress=False)
    # Killed after step 4 was logged but before it was saved: only step 3 survives.
    shutil.rmtree(out / "checkpoints" / "4")
    with pytest.raises(ValueError, match="already holds a run"):
        train_loop.fit(tiny.run, tiny.model, tiny.hyper, dataset, out, progress=False)
    with pytest.raises(ValueError, match="hyper.lr_g"):
        train_loop.fit(tiny.run, tiny.model, tiny.hyper.replace(lr_g=1e-3), dataset, out,
                       resume=True, progress=False)
    with pytest.raises(ValueError, match="run.augment"):
        train_loop.fit(dataclasses.replace(tiny.run, augment=True), tiny.model, tiny.hyper,
                       dataset, out, resume=True, progress=False)
    # how long it goes on and how much it keeps may change: the steps stay the same
    again = train_loop.fit(dataclasses.replace(tiny.run, keep=5), tiny.model, tiny.hyper,
                           dataset, out, resume=True, progress=False)
    assert again["step"] == 6
    assert all(np.array_equal(a, b) for a, b in zip(run_files.leaves(again["state"]),
                                                    run_files.leaves(res["state"]), strict=True))
    assert run_files.lines(out / "metrics.jsonl") == run_files.lines(full / "metrics.jsonl")
    assert run_files.lines(out / "metrics.jsonl", "eval") == run_files.lines(
        full / "metrics.jsonl", "eval")


def test_nan_loss_stops_after_saving_the_last_good_state(dataset, tmp_path, monkeypatch, run_files,
                                                         tiny):
    real = data.batches

    def poisoned(*a, **kw):
        for i, b in enumerate(real(*a, **kw), start=kw.get("start", 0) + 1):
            if i == 3:
                b = {**b, "heuristic": np.full_like(b["heuristic"], np.nan)}
            yield b

    monkeypatch.setattr(train_loop.data_lib, "batches", poisoned)
    out = tmp_path / "nan"
    with pytest.raises(train_loop.NonFiniteLoss, match=r"step 3: g_loss = nan.*step 2"):
        train_loop.fit(tiny.run, tiny.model, tiny.hyper, dataset, out, progress=False)
    st, meta = checkpoint.load(out)
    assert meta["step"] == int(st.step) == 2
    assert all(np.isfinite(x).all() for x in run_files.leaves(st))
    assert [r["step"] for r in run_files.lines(out / "metrics.jsonl")] == [1, 2]


def test_data_that_does_not_fit_the_model_is_refused(dataset, tmp_path, tiny):
    big = dataclasses.replace(tiny.model, size=64)
    with pytest.raises(ValueError, match="model resolution 32 x 32.*64 x 64"):
        train_loop.fit(tiny.run, big, tiny.hyper, dataset, tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()  # refused before anything was written
    with pytest.raises(FileNotFoundError, match="no dataset"):
        train_loop.fit(tiny.run, tiny.model, tiny.hyper, tmp_path, tmp_path / "y", progress=False)
    with pytest.raises(FileNotFoundError, match="no run to resume"):
        train_loop.fit(tiny.run, tiny.model, tiny.hyper, dataset, tmp_path / "z", resume=True,
                       progress=False)


def test_cli_settings_reach_the_right_config():
    run, model, hyper = train_loop.resolve_config(
        "tiny", [("lr_g", 1), ("saturating", False), ("enc_widths", [4, 4, 4]),
                 ("eval_every", 7)], steps=9, batch_size=None)
    assert hyper.lr_g == 1.0 and isinstance(hyper.lr_g, float)
    assert model.saturating is False and model.enc_widths == (4, 4, 4)
    assert run.eval_every == 7 and run.steps == 9 and run.batch_size == 4
    with pytest.raises(ValueError, match="no run, model or hyperparameter field 'lr'"):
        train_loop.resolve_config("tiny", [("lr", 1e-3)])
    with pytest.raises(ValueError, match="saturating=1: expected a bool"):
        train_loop.resolve_config("tiny", [("saturating", 1)])
    assert main(["train", "--preset", "tiny", "--data", "/nonexistent", "--out", "/tmp/x",
                 "--no-progress"]) == 2


@pytest.mark.slow
def test_eval_cli_on_a_trained_checkpoint(dataset, full_run, tmp_path):
    # 2 problems of 32 x 32, 2 seeds, 300 iterations: the planner programs of the next test's
    # 32 x 32 maps, compiled once for both
    out = tmp_path / "eval"
    assert main(["eval", "--checkpoint", str(full_run[0]), "--data", str(dataset), "--out",
                 str(out), "--per-family", "2", "--seeds", "2", "--iterations", "300",
                 "--no-progress"]) == 0
    summ = json.loads((out / "eval.json").read_text())
    fam = summ["families"]["bugtrap"]
    assert fam["problems"] == 2 and fam["group"] == "seen" and set(summ["groups"]) == {"seen"}
    assert set(fam["methods"]) == {"rrt_star", "hrrt_star", "hrrt_star_oracle",
                                   "hrrt_star_corridor", "informed_rrt_star",
                                   "hrrt_star_informed"}
    # every method's wall time, the two that learn nothing among them
    assert set(fam["wall_time"]) == set(fam["methods"]) | {
        "lattice_path", "hrrt_star/batched", "hrrt_star_informed/batched"}
    assert fam["wall_time"]["hrrt_star_corridor"]["heuristic_ms"] > 0
    assert fam["lattice_cost_ratio"]["success"] == 1.0 and fam["best_classical"]
    assert fam["oracle_heuristic"]["iou"] == 1.0  # the oracle is the ground truth itself
    assert 0 <= fam["heuristic"]["safe"] <= 1
    assert summ["groups"]["seen"]["first_solution_speedup"]["problems"] <= 2
    oc = summ["groups"]["seen"]["ompl_check"]  # OMPL ran the first problems of each family
    assert oc["problems"] == 2 * len(summ["families"]) and oc["runs"] == 2 * oc["problems"]
    assert 0 <= oc["ompl_success"] <= 1 and "oracle_gain_ratio" in fam
    assert "| bugtrap | 2 |" in (out / "eval.md").read_text()
    assert (out / "eval_speedups.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_eval_on_any_folder_of_maps(full_run, tmp_path):
    """``rgm-jax eval --maps DIR``: map files of two shapes (one not square) and problems.json,
    one group named after the folder, the optimum computed where it is not given; bad entries
    named; and the same maps as MovingAI .map files with a .scen file (the same programs: the
    same shapes and batches)."""
    from rgm_jax.data import mapio

    d = tmp_path / "my maps"
    d.mkdir()
    wall = np.zeros((32, 32), bool)
    wall[4:28, 15:17] = True
    np.save(d / "wall.npy", wall)
    big = np.zeros((24, 40), bool)  # 24 rows, 40 columns
    big[4:20, 18:22] = True
    mapio.save_png(d / "big.png", big)
    probs = [dict(map="wall.npy", start=[4.5, 16.5], goal=[27.5, 16.5]),
             dict(map="wall.npy", start=[2.5, 2.5], goal=[29.5, 29.5], optimal_cost=38.184),
             dict(map="big.png", start=[5.5, 12.5], goal=[34.5, 12.5])]
    (d / "problems.json").write_text(json.dumps(probs))
    out = tmp_path / "eval"
    assert main(["eval", "--run", str(full_run[0]), "--maps", str(d), "--out", str(out),
                 "--seeds", "2", "--iterations", "300", "--ompl-problems", "0",
                 "--no-progress"]) == 0
    summ = json.loads((out / "eval.json").read_text())
    assert set(summ["groups"]) == {"my maps"}
    assert set(summ["families"]) == {"my maps 32x32", "my maps 24x40"}
    g = summ["groups"]["my maps"]
    assert g["problems"] == 3 and g["maps"] == 2 and g["runs"] == 2 * 3
    for k in ("first_solution_speedup", "near_optimal_speedup", "informed_near_optimal_speedup"):
        assert g[k]["problems"] == 3, k
    assert set(g["methods"]["rrt_star"]["success_at_budget"]) == {"first", "near_optimal"}
    assert "| my maps |" in (out / "eval.md").read_text()
    bad = [dict(map="wall.npy", start=[16.0, 10.5], goal=[27.5, 16.5])]  # start in the wall
    (d / "problems.json").write_text(json.dumps(bad))
    assert main(["eval", "--run", str(full_run[0]), "--maps", str(d), "--out", str(out),
                 "--no-progress"]) == 2
    # MovingAI: .map files and a .scen file (cells; the lengths bound the optimum from above,
    # as octile lengths do)
    m = tmp_path / "movingai"
    m.mkdir()
    mapio.save_map(m / "wall.map", wall)
    mapio.save_map(m / "big.map", big)
    scen = [(0, "wall.map", 32, 32, 4, 16, 27, 16, 40.0),
            (1, "wall.map", 32, 32, 2, 2, 29, 29, 45.0),  # left out by --per-map 2
            (2, "wall.map", 32, 32, 29, 29, 2, 2, 45.0),
            (0, "big.map", 40, 24, 5, 12, 34, 12, 40.0)]
    (m / "bench.scen").write_text("version 1\n" + "".join(
        "\t".join(map(str, r)) + "\n" for r in scen))
    assert main(["eval", "--run", str(full_run[0]), "--maps", str(m), "--per-map", "2",
                 "--out", str(tmp_path / "eval_scen"), "--seeds", "2", "--iterations", "300",
                 "--ompl-problems", "0", "--no-progress"]) == 0
    summ = json.loads((tmp_path / "eval_scen" / "eval.json").read_text())
    assert set(summ["families"]) == {"movingai 32x32", "movingai 24x40"}
    assert summ["groups"]["movingai"]["problems"] == 3


@pytest.mark.slow
def test_heuristic_and_plan_with_a_checkpoint_on_a_map_of_another_size(full_run, tmp_path):
    run, start, goal = str(full_run[0]), "30.5,32.5", "5.5,32.5"
    common = ["--map", "examples/bugtrap.map", "--start", start, "--goal", goal]
    assert main(["heuristic", "--run", run, *common, "--out", str(tmp_path / "h.png")]) == 0
    h = np.load(tmp_path / "h.npy")
    assert h.shape == (64, 64) and h.dtype == np.float32 and 0 <= h.min() <= h.max() <= 1
    from PIL import Image

    png = np.asarray(Image.open(tmp_path / "h.png"), np.float32) / 255
    np.testing.assert_allclose(png, h, atol=0.5 / 255 + 1e-6)  # the same heuristic, 8-bit
    for extra in (["--heuristic", str(tmp_path / "h.png")], ["--run", run]):
        out = tmp_path / extra[0][2:]
        assert main(["plan", *common, *extra, "--iterations", "300", "--out", str(out)]) == 0
        res = json.loads((out / "result.json").read_text())
        assert res["config"]["algorithm"] == "hrrt_star" and res["heuristic"]
    same = ["--map", "examples/bugtrap.map", "--start", start, "--goal", start]
    assert main(["heuristic", "--run", run, *same, "--out", str(tmp_path / "x")]) == 2
    assert main(["plan", *same, "--out", str(tmp_path / "y")]) == 2
    assert main(["plan", *common, "--run", run, "--heuristic", "h.png", "--out", "x"]) == 2


def test_a_corrupt_checkpoint_is_named_and_the_other_steps_offered(dataset, full_run, tmp_path,
                                                                   tiny):
    run = tmp_path / "run"
    shutil.copytree(full_run[0], run)
    ck = run / "checkpoints"
    assert sorted(int(p.stem) for p in (ck / "sha256").glob("*.json")) == [3, 6]
    big = max((ck / "6").rglob("*"), key=lambda f: f.stat().st_size if f.is_file() else 0)
    big.write_bytes(big.read_bytes()[:50])  # a save cut short
    with pytest.raises(checkpoint.CheckpointError) as e:
        checkpoint.load(run)
    assert str(big) in str(e.value) and "[3]" in str(e.value)
    state, meta = checkpoint.load(run, step=3)  # the offered step is good
    assert meta["step"] == 3 and int(state.step) == 3
    with pytest.raises(checkpoint.CheckpointError, match="may be good"):  # resume says so
        train_loop.fit(tiny.run, tiny.model, tiny.hyper, dataset, run, resume=True, progress=False)



def test_a_checkpoint_that_does_not_match_its_config(full_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(full_run[0], run)
    shutil.rmtree(run / "checkpoints" / "sha256")  # as a checkpoint from before the records
    meta = run / "checkpoints" / "6" / "meta" / "metadata"
    m = json.loads(meta.read_text())
    m["model"]["dec_widths"] = [w * 2 for w in m["model"]["dec_widths"]]
    meta.write_text(json.dumps(m))
    with pytest.raises(checkpoint.CheckpointError, match="do not match its model config"):
        checkpoint.load(run)


def test_run_config_is_checked():
    with pytest.raises(ValueError, match="RunConfig.save_every=0"):
        train_loop.RunConfig(save_every=0)
    with pytest.raises(ValueError, match="RunConfig.disk_radius"):
        train_loop.RunConfig(disk_radius=0.0)
