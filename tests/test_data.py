"""The dataset pipeline on the tiny preset: ground truth, shards, manifest, resume, iterator."""

import json
import shutil

import jax
import numpy as np
import pytest

from rgm_jax import data, encodings, geometry, io_utils
from rgm_jax.data import builder, ground_truth
from rgm_jax.data import maps as maps_lib

CFG = data.PRESETS["tiny"]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from rgm_jax.cli import main

    out = tmp_path_factory.mktemp("tiny")
    assert main(["data", "build", "--preset", "tiny", "--out", str(out)]) == 0
    assert json.loads((out / "build_time.json").read_text())["wall_s"] > 0
    return out, json.loads((out / "manifest.json").read_text())


def _files(out):
    return {p.name: io_utils.sha256(p) for p in sorted(out.glob("*.npz"))}


def test_manifest_describes_the_shards(built):
    out, man = built
    assert man["complete"] and man["ground_truth"] == "rrt50" and man["seed"] == CFG.seed
    assert man["resolution"] == {"plan": 32, "model": 32}
    assert {s["file"] for s in man["shards"]} == set(_files(out))
    assert man["config"] == CFG.to_json()
    for s in man["shards"]:
        assert io_utils.sha256(out / s["file"]) == s["sha256"]
        assert s["kept"] + s["dropped"] == s["problems"] == len(s["dropped_quality"]) + s["kept"]
    train = man["counts"]["train"]
    assert set(train) == set(CFG.split.train)
    assert set(man["counts"]["test"]) == set(CFG.split.train + CFG.split.unseen)
    assert sum(c["problems"] for c in train.values()) == sum(
        p.maps * p.pairs for p in CFG.parts if p.split == "train")
    assert not list(out.glob(".*.tmp")), "temporary files left behind"


def test_open_gives_the_manifest_as_attributes(built):
    """``data.open``: the manifest's fields as attributes, the shards as written, the arrays
    of a split as ``load`` reads them, and each problem's map at the planning resolution."""
    out, man = built
    ds = data.open(out)
    assert ds.config == CFG and ds.complete and ds.counts == man["counts"]
    assert (ds.name, ds.seed, ds.plan_res, ds.model_res) == (CFG.name, CFG.seed, 32, 32)
    assert ds.ground_truth == CFG.gt and ds.train_families == CFG.split.train
    assert [s.to_json() for s in ds.shards] == man["shards"]
    assert set(ds.splits) == {"train", "test"}
    assert ds.families("test") == tuple(sorted(CFG.split.train + CFG.split.unseen))
    fam = ds.families("test")[0]
    d = ds.load("test", families=(fam,))
    occ, map_id = ds.plan_maps("test", fam)
    assert len(map_id) == len(d["start"]) and occ.shape[1:] == (32, 32)
    # every problem's start is free on its map, and its model map is that map
    r, c = d["start"][:, 1].astype(int), d["start"][:, 0].astype(int)
    assert not occ[map_id, r, c].any()
    assert (occ[map_id] == d["maps_model"]).all()  # plan_res == model_res in tiny


def test_plan_maps_number_the_maps_across_shards(tmp_path):
    """Two shards of one family: the second shard's problems point past the first's maps."""
    from rgm_jax.data.dataset import Shard, write_manifest

    rng = np.random.default_rng(0)
    shards, want = [], []
    for k, M in enumerate((3, 2)):
        occ = rng.random((M, 8, 8)) > 0.5
        idx = np.array([M - 1, 0, M - 1], np.int32)
        arrays = dict(maps=occ, maps_model=occ, map_index=idx, start=np.ones((3, 2), np.float32),
                      goal=np.ones((3, 2), np.float32), heuristic=np.zeros((3, 8, 8), np.uint8),
                      quality=np.ones(3, np.float32))
        f = f"train-bugtrap-{k:04d}.npz"
        shards.append(Shard(f, "train", "bugtrap", (3 * k, 3 * k + M),
                            io_utils.write_npz_atomic(tmp_path / f, arrays),
                            dict(problems=3, kept=3, dropped=0)))
        want.append(occ[idx])
    ds = write_manifest(tmp_path, CFG, shards, shards, complete=True)
    occ, map_id = ds.plan_maps("train", "bugtrap")
    assert occ.shape == (5, 8, 8) and map_id.tolist() == [2, 0, 2, 4, 3, 4]
    assert (occ[map_id] == np.concatenate(want)).all()
    assert (ds.load("train")["maps_model"] == np.concatenate(want)).all()


def test_an_older_manifest_opens_and_an_unreadable_one_says_how_to_rebuild(built, tmp_path):
    out, man = built
    copy = tmp_path / "old"
    shutil.copytree(out, copy)
    older = json.loads(json.dumps(man))
    del older["plan"]  # manifests before builds recorded their plan
    del older["config"]["gt"]["downsample"]  # before the field existed: "area"
    (copy / "manifest.json").write_text(json.dumps(older))
    assert data.open(copy).config == CFG
    assert data.open(copy).load("train")["start"].shape == data.load(out)["start"].shape
    for change in (dict(format=2), dict(config={**man["config"], "unknown_field": 1}),
                   dict(shards=[{"file": "x.npz"}])):
        (copy / "manifest.json").write_text(json.dumps({**man, **change}))
        with pytest.raises(ValueError, match="rgm-jax data build"):
            data.open(copy)
    (copy / "manifest.json").write_text("{not json")
    with pytest.raises(ValueError, match="rgm-jax data build"):
        data.open(copy)
    with pytest.raises(FileNotFoundError, match="no dataset manifest"):
        data.open(tmp_path / "nowhere")


def test_ground_truth_is_free_and_connects(built):
    out, man = built
    n = 0
    for s in man["shards"]:
        with np.load(out / s["file"]) as z:
            for i in range(len(z["start"])):
                occ = z["maps"][z["map_index"][i]]
                h = z["heuristic"][i] > 0
                assert not (h & occ).any(), f"{s['file']}[{i}]: heuristic on an obstacle"
                assert ground_truth.connects(h, z["start"][i], z["goal"][i]), s["file"]
                assert z["quality"][i] >= CFG.gt.min_success
                n += 1
    assert n == sum(s["kept"] for s in man["shards"]) > 10


def test_corridor_ground_truth_is_free_and_connects():
    rng = np.random.default_rng(0)
    occ = rng.random((3, 24, 24)) < 0.2
    s, g = np.tile([1.5, 1.5], (3, 1)), np.tile([22.5, 22.5], (3, 1))
    occ[:, 1, 1] = occ[:, 22, 22] = False
    ok = np.array([np.isfinite(geometry.optimal_cost(o, a, b)[0])
                   for o, a, b in zip(occ, s, g, strict=True)])
    masks, q = ground_truth.corridor(occ[ok], s[ok], g[ok])
    assert ok.any() and (q == 1).all()
    for m, o, a, b in zip(masks, occ[ok], s[ok], g[ok], strict=True):
        assert not (m & o).any() and ground_truth.connects(m, a, b)


def test_rebuild_is_byte_identical_and_resumes(built, tmp_path):
    out, man = built
    again = tmp_path / "again"
    data.build(CFG, again, progress=False)
    assert _files(again) == _files(out)
    # A killed build: one shard lost, one truncated, a temporary file left over.
    names = sorted(_files(again))
    (again / names[0]).unlink()
    with open(again / names[1], "r+b") as f:
        f.truncate(100)
    (again / f".{names[2]}.xyz.tmp").write_bytes(b"partial")
    untouched = again / names[3]
    mtime = untouched.stat().st_mtime_ns
    data.build(CFG, again, progress=False)
    assert _files(again) == _files(out)
    assert untouched.stat().st_mtime_ns == mtime, "a good shard was rebuilt"


def test_corrupt_shard_is_never_read(built, tmp_path):
    out, man = built
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    bad = next(s["file"] for s in man["shards"] if s["split"] == "train")
    raw = bytearray((copy / bad).read_bytes())
    raw[-50] ^= 0xFF
    (copy / bad).write_bytes(bytes(raw))
    with pytest.raises(data.CorruptShardError, match=bad):
        data.load(copy, "train")
    m = json.loads((copy / "manifest.json").read_text())
    m["complete"] = False  # as a killed build leaves it: the test split done, train not yet
    m["shards"] = [s for s in m["shards"] if s["file"] != bad]
    (copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ValueError, match="did not finish the 'train' split"):
        data.load(copy, "train")
    kept = sum(c["kept"] for c in man["counts"]["test"].values())
    assert len(data.load(copy, "test")["start"]) == kept
    del m["plan"]  # a manifest from before plans were written: nothing is read unfinished
    (copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ValueError, match="did not finish"):
        data.load(copy, "test")
    with pytest.raises(FileNotFoundError, match="manifest"):
        data.load(tmp_path / "nothing")


def test_other_config_in_the_same_folder_is_refused(built, tmp_path):
    out, _ = built
    copy = tmp_path / "c"
    shutil.copytree(out, copy)
    import dataclasses

    with pytest.raises(ValueError, match="another config"):
        data.build(dataclasses.replace(CFG, seed=1), copy, progress=False)
    # a manifest written before GroundTruthConfig.downsample existed is the same config
    m = json.loads((copy / "manifest.json").read_text())
    del m["config"]["gt"]["downsample"]
    (copy / "manifest.json").write_text(json.dumps(m))
    before = _files(copy)
    data.build(CFG, copy, progress=False)
    assert _files(copy) == before
    with pytest.raises(ValueError, match="another config"):
        data.build(dataclasses.replace(CFG, gt=dataclasses.replace(CFG.gt, downsample="max")),
                   copy, progress=False)


def test_batches(built):
    out, _ = built
    d = data.load(out, "train")
    fams = set(d["family"])
    assert fams <= set(CFG.split.train) and len(fams) >= 2
    it = data.batches(d, jax.random.key(0), 4, disk_radius=1.5)
    b = next(it)
    assert b["map"].shape == (4, 32, 32, 1) and b["state"].shape == (4, 32, 32, 2)
    assert b["heuristic"].shape == (4, 32, 32, 1)
    for v in b.values():
        assert v.dtype == np.float32 and v.min() >= 0 and v.max() <= 1
    assert (b["state"].reshape(4, -1, 2).sum(1) > 0).all()  # every disk drawn
    # Starts and goals are free cell centres: a half-cell disk is their cell, never on the map.
    b0 = next(data.batches(d, jax.random.key(0), 4, disk_radius=0.5))
    assert (b0["state"].reshape(4, -1, 2).sum(1) == 1).all()
    assert not (b0["state"] * b0["map"]).any()
    again = next(data.batches(d, jax.random.key(0), 4, disk_radius=1.5))
    other = next(data.batches(d, jax.random.key(1), 4, disk_radius=1.5))
    np.testing.assert_array_equal(b["heuristic"], again["heuristic"])
    assert not np.array_equal(b["heuristic"], other["heuristic"])
    only = data.load(out, "test", families=("forest",))
    assert set(only["family"]) == {"forest"}
    with pytest.raises(ValueError, match="exceeds"):
        next(data.batches(only, jax.random.key(0), 10_000))


def test_batches_resume_at_any_index(built):
    d = data.load(built[0], "train")
    per_epoch = len(d["start"]) // 4
    it = data.batches(d, jax.random.key(3), 4)
    seq = [next(it)["heuristic"] for _ in range(2 * per_epoch + 1)]
    for n in (1, per_epoch - 1, per_epoch, 2 * per_epoch):  # inside, at and across epochs
        np.testing.assert_array_equal(next(data.batches(d, jax.random.key(3), 4, start=n))[
            "heuristic"], seq[n], err_msg=f"start={n}")
    # every problem once per epoch (the permutation, not a resample)
    idx = np.concatenate([np.flatnonzero(
        (d["heuristic"] == (h[..., 0] * 255).round()).all((1, 2)))[:1] for h in
        np.concatenate(seq[:per_epoch])])
    assert len(set(idx.tolist())) == len(idx)


def test_state_images_are_disks():
    img = encodings.state_images(np.array([[4.5, 2.5]]), np.array([[10.0, 10.0]]), 16, 1.0)
    assert img.shape == (1, 16, 16, 2)
    assert img[0, 2, 4, 0] == 1 and img[0, 2, 6, 0] == 0 and img[0, 2, 4, 1] == 0
    assert img[0, ..., 1].sum() == 4  # the 4 centres within 1 cell of a grid vertex


def test_one_path_planned_at_201_is_above_one_half_at_64():
    """The paper preset's ground truth: a single one-cell path on the 201 x 201 planning grid
    sets every 64 x 64 model cell it crosses (max-pooling), where area resampling leaves
    most of them below 0.5."""
    rng = np.random.default_rng(0)
    occ = np.zeros((201, 201), bool)
    pts = np.cumsum(rng.uniform(-25, 25, (12, 2)), axis=0) + 100
    path = np.clip(pts, 0, 200.9)
    mask = ground_truth._paint_paths(occ, [path], 1.0)
    up = encodings.to_model_res(mask[None], 64, "max")[0]
    r, c = np.nonzero(mask)
    crossed = np.zeros((64, 64), bool)
    crossed[((r + 0.5) * 64 / 201).astype(int), ((c + 0.5) * 64 / 201).astype(int)] = True
    np.testing.assert_array_equal(up > 0.5, crossed)
    assert ground_truth.connects(up > 0.5, path[0] * 64 / 201, path[-1] * 64 / 201)
    area = encodings.to_model_res(mask[None], 64)[0]
    assert (area[crossed] > 0.5).mean() < 0.2
    assert data.PRESETS["paper"].gt.downsample == "max"


def _moved(p_2, k, s):
    """Where symmetry k takes the point (x, y) of an s-cell square (data.symmetry's doc)."""
    x, y = p_2
    for _ in range(k % 4):
        x, y = y, s - x
    return np.array([s - x, y] if k >= 4 else [x, y])


def test_symmetries_move_the_image_as_they_move_its_points():
    """A start/goal image under each of the 8 symmetries is the image drawn at the moved
    points, and the 8 images of an asymmetric map are all different."""
    s, rng = 16, np.random.default_rng(0)
    start, goal = rng.uniform(1, s - 1, 2), rng.uniform(1, s - 1, 2)
    img = encodings.state_images(start[None], goal[None], s, 2.5)
    occ = (rng.random((1, s, s, 1)) > 0.5).astype(np.float32)
    seen = set()
    for k in range(8):
        moved = data.symmetry(img, np.array([k]))
        want = encodings.state_images(_moved(start, k, s)[None], _moved(goal, k, s)[None], s, 2.5)
        np.testing.assert_array_equal(moved, want, err_msg=f"symmetry {k}")
        seen.add(data.symmetry(occ, np.array([k])).tobytes())
    assert len(seen) == 8


def test_augmented_batches_resume_and_use_every_symmetry(built):
    d = data.load(built[0], "train")
    it = data.batches(d, jax.random.key(3), 4, augment=True)
    seq = [next(it) for _ in range(3)]
    again = next(data.batches(d, jax.random.key(3), 4, start=2, augment=True))
    for k in seq[2]:
        np.testing.assert_array_equal(again[k], seq[2][k])
    plain = data.batches(d, jax.random.key(3), 4)
    flat = [next(plain) for _ in range(3)]
    pairs = [(a[k][i:i + 1], b[k][i:i + 1]) for a, b in zip(seq, flat, strict=True)
             for k in ("map", "state", "heuristic") for i in range(4)]
    # the same problems in the same order, each one turned or mirrored as a whole
    for aug, orig in pairs:
        assert any(np.array_equal(data.symmetry(orig, np.array([k])), aug) for k in range(8))
    assert sum(np.array_equal(a, o) for a, o in pairs) < len(pairs)


def _killed_build_rerun(ctx):
    """``rgm-jax data build --preset tiny`` killed with SIGKILL once the first shard is in the
    manifest, in the middle of the next one, then run again to its end; ``(folder, the
    manifest the kill left)``. A background job (tests/conftest.py)."""
    import os
    import subprocess
    import sys

    run = ctx.tmp / "killed"
    cmd = [sys.executable, "-m", "rgm_jax.cli", "data", "build", "--preset", "tiny", "--out",
           str(run)]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    why = ctx.kill_when(cmd, run / "manifest.json", env=env)
    assert not why, f"the kill once the manifest was written: {why}"
    half = json.loads((run / "manifest.json").read_text())
    again = ctx.popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    err = again.communicate(timeout=600)[1]
    assert again.returncode == 0, err[-2000:]
    return run, half


@pytest.mark.slow
@pytest.mark.background.with_args(_killed_build_rerun)
def test_a_build_killed_with_sigkill_then_rerun_equals_an_uninterrupted_one(built, background):
    out, man = built
    run, half = background.result(_killed_build_rerun)
    assert not half["complete"] and len(half["shards"]) < len(man["shards"])
    again = json.loads((run / "manifest.json").read_text())
    assert again["complete"] and again["shards"] == man["shards"]  # same files, same hashes
    assert _files(run) == _files(out)


def test_no_layout_appears_twice_across_the_splits():
    """The small preset's plan, worked out in full: every map of a family has a layout no other
    map of the family has, across train, val and test; gaps needs redraws to get there."""
    from rgm_jax.cli import DATA_PRESETS

    assert set(DATA_PRESETS) == set(data.PRESETS)
    cfg = data.PRESETS["small"]
    att = builder.layout_attempts(cfg)
    for fam in ("bugtrap", "gaps", "rooms", "forest", "maze"):
        seen = {}
        for part in (p for p in cfg.parts if p.family == fam):
            for m in range(part.maps):
                h = encodings.layout_hash(builder._map(cfg, part, m, att[part.split, fam][m])[1])
                assert h not in seen, (fam, part.split, m, seen.get(h))
                seen[h] = (part.split, m)
        assert len(seen) == sum(p.maps for p in cfg.parts if p.family == fam)
    assert sum(a > 0 for (s, f), v in att.items() if f == "gaps" for a in v) >= 1
    # the shipped checkpoint's dataset needed no redraw: its shards are what they were
    small_v1 = builder.layout_attempts(data.PRESETS["small_v1"])
    assert all(a == 0 for v in small_v1.values() for a in v)
    counts = {s: sum(p.maps * p.pairs for p in cfg.parts if p.split == s) for s in data.SPLITS}
    assert counts["train"] >= 10_000
    assert all(p.maps >= 32 for p in cfg.parts if p.split == "val")
    assert all(p.maps >= 64 for p in cfg.parts if p.split == "test")
    assert {p.family for p in cfg.parts if p.split == "val"} == set(maps_lib.FAMILIES)


def test_paper_evaluation_maps_are_no_training_map():
    """The 201 x 201 validation and test maps (``paper``, 32 of every family) share no layout
    with any training map the shipped model (``small``) or a paper-trained one saw, compared
    by layout hash at 201 and at the model's 64; nor do validation and test at 201."""
    pc, sc = data.PRESETS["paper"], data.PRESETS["small"]
    pa, sa = builder.layout_attempts(pc), builder.layout_attempts(sc)
    assert all(p.maps >= 32 for p in pc.parts if p.split in ("val", "test"))
    for res in (201, 64):
        train = [builder.layout_hashes(pc, "train", res, pa),
                 builder.layout_hashes(sc, "train", res, sa)]
        held = {s: builder.layout_hashes(pc, s, res, pa) for s in ("val", "test")}
        for split, fams in held.items():
            assert set(fams) == set(maps_lib.FAMILIES)
            for fam, h in fams.items():
                assert len(h) == 32, (split, fam)
                for t in train:
                    assert not h & t.get(fam, set()), (res, split, fam)
        if res == 201:
            assert all(not held["val"][f] & held["test"][f] for f in maps_lib.FAMILIES)
