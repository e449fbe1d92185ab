"""The model study's arms (docs/model.md, "The model study"): the path term against an exact
shortest path, a step without discriminators against the supervised step written out by hand,
the U-Net generator, and the configs that choose them."""

import dataclasses
import heapq
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from rgm_jax import train
from rgm_jax.models import sample_noise
from rgm_jax.train import loop as train_loop
from rgm_jax.train import losses

UNOPTIMISED = {**train.step_compiler_options(), "xla_backend_optimization_level": 0}
B, S = 4, 32


def dijkstra(cost_HxW, free_HxW, start_HxW, goal_HxW):
    """The cheapest 4-connected chain of free cells from a start cell to a goal cell, a chain
    costing the sum of its cells' costs: (cost, cells) or (inf, [])."""
    H, W = cost_HxW.shape
    dist = np.full((H, W), np.inf)
    prev = {}
    pq = []
    for r, c in zip(*np.nonzero(start_HxW & free_HxW), strict=True):
        dist[r, c] = cost_HxW[r, c]
        heapq.heappush(pq, (dist[r, c], r, c))
    while pq:
        d, r, c = heapq.heappop(pq)
        if d > dist[r, c]:
            continue
        if goal_HxW[r, c]:
            cells = [(r, c)]
            while cells[-1] in prev:
                cells.append(prev[cells[-1]])
            return d, cells
        for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= rr < H and 0 <= cc < W and free_HxW[rr, cc]:
                nd = d + cost_HxW[rr, cc]
                if nd < dist[rr, cc]:
                    dist[rr, cc], prev[(rr, cc)] = nd, (r, c)
                    heapq.heappush(pq, (nd, rr, cc))
    return np.inf, []


def test_path_cost_is_the_cheapest_free_chain_and_raises_h_along_it():
    """Random maps and heuristics: the value is Dijkstra's over free cells, 0 where no free
    chain joins start and goal (a wall across the map) or where the rounds are too few; the
    gradient is nonzero exactly on Dijkstra's chain, d cost / d h there."""
    rng = np.random.default_rng(3)
    P, H, W, floor = 8, 9, 11, 0.02
    h = rng.random((P, H, W)).astype(np.float32)
    occ = rng.random((P, H, W)) < 0.25
    start = np.zeros((P, H, W), bool)
    goal = np.zeros((P, H, W), bool)
    for p in range(P):  # anywhere, so that chains run in every direction
        r0, c0, r1, c1 = rng.integers(0, (H - 1, W - 1, H - 1, W - 1))
        if p == P - 1:  # either side of the wall below
            r0, r1 = 0, H - 1
        start[p, r0:r0 + 2, c0] = True
        goal[p, r1, c1:c1 + 2] = True
    goal &= ~start
    occ[start | goal] = False
    occ[-1, 4, :] = True  # a wall across the last map: no free chain
    cost = -np.log(floor + (1 - floor) * h.astype(np.float64))
    ref = [dijkstra(cost[p], ~occ[p], start[p], goal[p]) for p in range(P)]
    assert np.isinf(ref[-1][0]) and sum(np.isfinite(r[0]) for r in ref) >= 4

    f = jax.jit(losses.path_cost, static_argnums=4)
    got = np.asarray(f(h, occ, start, goal, H * W))
    want = np.array([r[0] if np.isfinite(r[0]) else 0.0 for r in ref])
    np.testing.assert_allclose(got, want, rtol=1e-5)
    far = np.array([len(cells) > 3 for _, cells in ref])  # chains of more than 2 rounds
    assert far.sum() >= 4 and not np.asarray(f(h, occ, start, goal, 2))[far].any()

    g = np.asarray(jax.grad(lambda x: f(x, occ, start, goal, H * W).sum())(jnp.asarray(h)))
    for p, (c, cells) in enumerate(ref):
        on = np.zeros((H, W), bool)
        for r, cc in cells:
            on[r, cc] = True
        assert (g[p][~on] == 0).all(), p
        if np.isfinite(c):
            np.testing.assert_allclose(g[p][on], -(1 - floor) / (floor + (1 - floor) * h[p][on]),
                                       rtol=1e-5)


@pytest.fixture(scope="module")
def batch(tiny_batch):
    return {k: jnp.asarray(v) for k, v in tiny_batch.items()}


@pytest.mark.slow
def test_a_step_without_discriminators_is_the_supervised_step(batch):
    """``adversarial=False`` with the path term: G's new parameters are one Adam step on the
    gradient of (pixel_weight x pixel BCE + path_weight x mean path cost / s), written out
    here with jax.grad and optax (float64); the discriminators, their statistics and their
    optimiser states come back untouched, bit for bit."""
    cfg = dataclasses.replace(train.PRESETS["tiny"], adversarial=False, path_iters=2 * S)
    hp = train.Hyper(pixel_weight=3.0, path_weight=0.5)
    st0 = train.init_state(jax.random.key(5), cfg, hp)
    kz = jax.random.key(9)
    with jax.enable_x64(True):
        st = train.astype(st0, np.float64)
        b = train.astype(batch, np.float64)
        new, m = jax.jit(train.train_step, compiler_options=UNOPTIMISED)(st, b, kz)
        m_, q_, real = b["map"], b["state"], b["heuristic"]
        z = sample_noise(kz, (B, S, S, 1), cfg.noise)

        def loss(gp):
            (h, logits), _ = train.generator(cfg).apply(
                {"params": gp, "batch_stats": st.g_stats}, q_, m_, z, train=True,
                mutable=["batch_stats"])
            path = losses.path_cost(h[-1, ..., 0], m_[..., 0] > 0.5, q_[..., 0] > 0.5,
                                    q_[..., 1] > 0.5, cfg.path_iters)
            return 3.0 * losses.pixel_loss(logits, real) + 0.5 * path.mean() / S, path

        (_, path), grads = jax.value_and_grad(loss, has_aux=True)(st.g_params)
        upd, _ = optax.scale_by_adam(b1=0.5, b2=0.999, eps=1e-8).update(grads, st.g_opt)
        want = jax.tree.map(lambda p, u: p - st.hyper.lr_g * u, st.g_params, upd)
        for x, y in zip(jax.tree.leaves(new.g_params), jax.tree.leaves(want), strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12)
        assert (np.asarray(path) > 0).all()  # every problem's chain counted
        np.testing.assert_allclose(m["path"], path.mean() / S, rtol=1e-9)
    assert float(m["g_adv"]) == 0.0 and float(m["d1_loss"]) == 0.0 and float(m["d2_fake"]) == 0
    d = lambda s: (s.d1_params, s.d1_stats, s.d2_params, s.d2_stats, s.d1_opt, s.d2_opt)  # noqa
    for x, y in zip(jax.tree.leaves(d(new)), jax.tree.leaves(d(st)), strict=True):
        np.testing.assert_array_equal(x, y)


def test_the_unet_arm_trains_and_generates_one_pass(batch):
    """The U-Net takes the generator's place everywhere: a step, ``generate`` (one output),
    a pixel loss that falls on a fixed batch, and the layers (skips included) it should have."""
    cfg = dataclasses.replace(train.PRESETS["tiny"], arch="unet", T=1, adversarial=False,
                              unet_widths=(8, 16, 32))
    st = train.init_state(jax.random.key(1), cfg, train.Hyper(lr_g=3e-3, pixel_weight=10.0))
    step = jax.jit(train.train_step, compiler_options=UNOPTIMISED)
    pix = []
    for _ in range(10):
        st, m = step(st, batch)
        pix.append(float(m["pixel"]))
    assert np.mean(pix[-3:]) < 0.8 * pix[0], pix
    h = train.generate(st, batch["map"], batch["state"], jax.random.key(0))
    assert h.shape == (1, B, S, S, 1) and float(h.min()) >= 0 and float(h.max()) <= 1
    # Its parameters counted by hand (3 x 3 kernels without bias, BatchNorm's scale and
    # offset; the skips double the first decoder CBR's input at each level): in 3->8 232,
    # enc_0 592, down_1 1184, enc_1 2336, down_2 4672, enc_2 9280, one residual block 18560,
    # up_1 32->16 4640, dec_1a 32->16 4640, dec_1b 2336, up_0 16->8 1168, dec_0a 16->8 1168,
    # dec_0b 592, out 8->1 with bias 73
    assert train.param_count(st.g_params) == 51473


def test_arm_configs_are_checked_and_old_runs_resume():
    tiny = train.PRESETS["tiny"]
    with pytest.raises(ValueError, match="arch"):
        dataclasses.replace(tiny, arch="resnet")
    with pytest.raises(ValueError, match="T must be 1"):
        dataclasses.replace(tiny, arch="unet")
    with pytest.raises(ValueError, match="path_iters"):
        dataclasses.replace(tiny, path_iters=-1)
    old = {"arch", "unet_widths", "adversarial", "path_iters"}
    saved = {k: v for k, v in tiny.to_json().items() if k not in old}
    assert train.ModelConfig.from_json(saved) == tiny  # a config saved before the arms
    run = {"run": {}, "hyper": {}, "data": {}}
    new = dict(run, model=tiny.to_json(), hyper={"path_weight": 0.0})
    train_loop._check_same_run(dict(run, model=saved), new, Path("r"))
    with pytest.raises(ValueError, match="model.adversarial"):
        train_loop._check_same_run(dict(run, model=saved),
                                   dict(new, model={**tiny.to_json(), "adversarial": False}),
                                   Path("r"))


def _study():
    import importlib.util
    path = Path(__file__).resolve().parents[1] / "experiments" / "model_study.py"
    spec = importlib.util.spec_from_file_location("model_study", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_study_decides_by_its_written_rules():
    """docs/model.md's rules on made-up scores: a gap larger than both seed spreads on the
    selection sample and half of it, same sign, on confirmation beats; a reversal on
    confirmation does not; of the arms level with the best the cheapest at inference ships,
    A at equal cost; the test split reads the survivors and A."""
    ms = _study()
    steps = {a: 30 * (k + 1) for k, a in enumerate(ms.ARMS)}

    def rows(scores):
        return [dict(arm=a, seed=sd, step=steps[a], all=dict(near=dict(median=v)))
                for a, per in scores.items() for sd, v in zip(ms.SEEDS, per, strict=True)]

    def run(sel, conf, gflop):
        return ms.decide(ms.arm_scores(rows(sel), steps), ms.arm_scores(rows(conf), steps),
                         gflop)

    gflop = dict(A=1.12, B=0.37, C=1.12, D=1.15, E=1.12)
    sel = dict(A=(3.0, 3.2), B=(2.0, 2.1), C=(3.1, 2.5), D=(2.0, 2.2), E=(3.0, 3.1))
    conf = dict(A=(3.0, 3.0), B=(2.2, 2.3), C=(3.0, 2.9), D=(3.3, 3.4), E=(2.9, 3.0))
    d = run(sel, conf, gflop)
    assert d["beaten_by"]["B"] == ["A", "C", "E"]  # C's own spread (0.21) is below B's gap
    assert d["beaten_by"]["D"] == [] and "D" in d["survivors"]  # confirmation reversed it
    assert d["ships"] == "A" and d["ships_seed"] == 1 and d["test_reads"] == ["A", "C", "D", "E"]
    sel["B"], conf["B"] = (3.1, 3.2), (3.0, 3.1)  # level with the best, a third of the cost
    d = run(sel, conf, gflop)
    assert d["ships"] == "B" and "B" in d["level_with_best"]
    gflop["B"] = 1.2  # no longer cheaper: A at equal cost
    assert run(sel, conf, gflop)["ships"] == "A"


def test_a_cached_row_without_a_digest_is_kept_only_for_the_same_model(tmp_path, monkeypatch):
    """A row cached before the parameters' digest joined the tag is taken over by a model
    whose heuristics score the same on every problem, and dropped for one that differs in one
    problem's mass by one ulp (a retrained run that did not come out the same)."""
    from types import SimpleNamespace

    from rgm_jax.evaluate.results import Runs

    ms = _study()
    monkeypatch.setattr(ms, "OUT", tmp_path)
    B = 5
    rng = np.random.default_rng(0)
    scores = {k: rng.random(B) for k in ms._SCORES}
    runs = Runs(first_iter=rng.random((2, B)), first_cost=rng.random((2, B)),
                final_cost=rng.random((2, B)), success=np.ones((2, B), bool),
                hit=rng.random((2, B, 3)), iter_s=rng.random(B))
    legacy = dict(model="runs/x", step=3, sample="selection")

    def fill():
        ms.cached_runs(legacy, lambda: (runs, scores))

    tag = dict(legacy, params="abc")
    fill()
    ms._adopt_if_same(tag, lambda: SimpleNamespace(**scores))
    assert ms._cache(tag).exists() and not ms._cache(legacy).exists()
    got, x = ms.cached_runs(tag, lambda: pytest.fail("replanned a kept row"))
    np.testing.assert_array_equal(got.first_iter, runs.first_iter)
    np.testing.assert_array_equal(x["mass_on_obstacles"], scores["mass_on_obstacles"])

    fill()
    other = dict(scores, mass_on_obstacles=np.nextafter(scores["mass_on_obstacles"], 2.0))
    tag2 = dict(legacy, params="def")
    ms._adopt_if_same(tag2, lambda: SimpleNamespace(**other))
    assert not ms._cache(tag2).exists() and not ms._cache(legacy).exists()


def test_chain_cells_counts_the_shortest_free_chain():
    """The calibration's chain lengths against Dijkstra with unit costs on random maps (a wall
    across one: no chain), start and goal disks overlapping walls as in the data."""
    ms = _study()
    rng = np.random.default_rng(5)
    P, H, W = 12, 13, 17
    occ = rng.random((P, H, W)) < 0.3
    occ[-1, 6, :] = True
    start = np.zeros((P, H, W), bool)
    goal = np.zeros((P, H, W), bool)
    for p in range(P):
        r0, c0, r1, c1 = rng.integers(0, (H - 2, W - 2, H - 2, W - 2))
        if p == P - 1:
            r0, r1 = 0, H - 2
        start[p, r0:r0 + 2, c0:c0 + 2] = True
        goal[p, r1:r1 + 2, c1:c1 + 2] = True
    got = ms.chain_cells(~occ, start, goal)
    want = [dijkstra(np.ones((H, W)), ~occ[p], start[p], goal[p])[0] for p in range(P)]
    want = np.array([-1 if np.isinf(w) else int(w) for w in want])
    assert (want == -1).sum() >= 1 and (want > 4).sum() >= 4
    np.testing.assert_array_equal(got, want)


def test_the_goals_are_judged_at_their_written_thresholds():
    """issue_goals on made-up numbers at and just past each threshold: 90 % of the oracle's log
    gain, 2 points of success, 1.5x on unseen hard problems, 60 % of maze heuristics."""
    ms = _study()

    def goals(share, deficit, hard, conn):
        sp = lambda m: dict(median=m, ci95=(m, m))  # noqa: E731
        pooled = {"unseen near": dict(pairs={"shipped/oracle": dict(log_ratio=share,
                                                                   log_ci95=(share, share))}),
                  "unseen hard first": dict(speedup=dict(shipped=sp(hard))),
                  "hard first": dict(speedup=dict(shipped=sp(hard)))}
        st = dict(success_5pct=dict(maze=dict(rrt=0.6, new=0.6 + deficit),
                                    gaps=dict(rrt=0.9, new=0.95)))
        return {k: v["met"] for k, v in ms.issue_goals(pooled, st, conn).items()}

    assert goals(0.9, -0.02, 1.5, 0.6) == dict(share=True, success=True, hard=True, maze=True)
    assert goals(0.89, -0.021, 1.49, 0.59) == dict(share=False, success=False, hard=False,
                                                   maze=False)
    assert not goals(0.95, 0.0, None, 0.7)["hard"]  # no hard problems: not met
