"""The model study (issue 38): do the adversarial losses and the recurrence earn their keep?

Five arms, two training seeds each, trained to the same compute (XLA's FLOP count of one
lowered train step times the steps: the shipped recipe's 1800 steps at batch 8), each
checkpointed at a third, two thirds and all of it; scored on two disjoint validation samples
(the first and the last 16 maps of every family's 32: 64 problems a family each) at one
sampling rule, chosen beforehand on the selection sample. The arms, the rules and the
decision are in docs/model.md, "The model study", written before any run.

    python experiments/model_study.py plan                      # arms, FLOPs, steps
    python experiments/model_study.py train --arm B --seed 0    # resumable (rerun it)
    for s in 0 1; do (for arm in A B C D E; do                   # all ten, two at a time
      python experiments/model_study.py train --arm $arm --seed $s; done) & done
    python experiments/model_study.py rule                      # the sampling rule (selection)
    python experiments/model_study.py rule --sample confirmation  # it against the fixed rule
    python experiments/model_study.py score --sample selection  # every run x checkpoint
    python experiments/model_study.py score --sample confirmation --final-only
    python experiments/model_study.py report                    # the decision by the rules
    python experiments/model_study.py test                      # once, at the end
    python experiments/model_study.py pilot --run RUN           # a run outside the study

Runs go to ``runs/model_study/<arm>_s<seed>`` (gitignored, and not kept from one machine to
the next: the train loop above makes them again, bit for bit on the CPU they were made on),
exports with recomputed BatchNorm statistics beside them (``..._x<step>``, as the shipped model
was exported); every scored row's runs are cached under
``experiments/results/model_study/runs/`` by a hash of what fixes them (the parameters'
digest among it), so a rerun replans nothing it has.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
from pathlib import Path

from rgm_jax.machine import split_cpu_into_devices

if "train" not in sys.argv[1:2]:
    split_cpu_into_devices()  # before jax loads: plan_batch shards the problems over every core

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from rgm_jax import evaluate, machine, train
from rgm_jax.evaluate import report as eval_report
from rgm_jax.evaluate import suite as eval_suite
from rgm_jax.evaluate.results import ProblemSet, Runs
from rgm_jax.io_utils import to_json, write_json_atomic, write_npz_atomic, write_text_atomic
from rgm_jax.train import checkpoint
from rgm_jax.train import loop as train_loop

DATA = "data/small_v2_corridor"
RUNS = Path("runs/model_study")
OUT = Path("experiments/results/model_study")
SEEDS = (0, 1)
BUDGET_STEPS_A = 1800  # the shipped model's steps: the study's compute is the shipped compute
BATCH = 8
SAMPLES = {"selection": (0, 16), "confirmation": (16, 32)}  # maps of each family's val split
PER_FAMILY = 64
EVAL_SEEDS = 4
HARD_FIRST = 1000  # a hard problem: RRT*'s median first path past this many iterations
# Arm E's path term: rounds enough for the training problems' shortest free chains, and a
# weight that gives its gradient on G's parameters the pixel term's norm at initialisation
# (docs/model.md, "The model study", has the measurements behind both)
PATH_ITERS = 192
PATH_WEIGHT = 15.0

SMALL, HS = train.PRESETS["small"], train.HYPER_PRESETS["small"]
ARMS = {
    "A": ("the shipped recipe: T = 3, two discriminators, pixel term", SMALL, HS),
    "B": ("one pass, pixel loss only (T = 1, no discriminators: Neural RRT*'s recipe)",
          dataclasses.replace(SMALL, T=1, adversarial=False), HS),
    "C": ("the recurrence without discriminators (T = 3, pixel loss)",
          dataclasses.replace(SMALL, adversarial=False), HS),
    "D": ("a U-Net (32, 64, 128, two residual blocks at 16 x 16), pixel loss; its forward "
          "pass costs A's T = 3 passes",
          dataclasses.replace(SMALL, arch="unet", T=1, adversarial=False,
                              unet_widths=(32, 64, 128), n_res=2), HS),
    "E": ("C plus the path term (the cheapest free chain start to goal through h)",
          dataclasses.replace(SMALL, adversarial=False, path_iters=PATH_ITERS),
          dataclasses.replace(HS, path_weight=PATH_WEIGHT)),
}


def step_flops(model: train.ModelConfig, hyper: train.Hyper, B: int = BATCH) -> float:
    """XLA's FLOP count of one train step at batch ``B`` (lowered, before optimisation)."""
    s = model.size
    st = jax.eval_shape(lambda k: train.init_state(k, model, hyper), jax.random.key(0))
    b = {k: jax.ShapeDtypeStruct((B, s, s, c), jnp.float32)
         for k, c in (("map", 1), ("state", 2), ("heuristic", 1))}
    ca = jax.jit(train.train_step).lower(st, b).cost_analysis()
    return float((ca[0] if isinstance(ca, list | tuple) else ca)["flops"])


def forward_flops(model: train.ModelConfig, hyper: train.Hyper, B: int = 1) -> float:
    """XLA's FLOP count of the generator's inference (all its steps) for ``B`` problems."""
    s = model.size
    st = jax.eval_shape(lambda k: train.init_state(k, model, hyper), jax.random.key(0))
    x = {k: jax.ShapeDtypeStruct((B, s, s, c), jnp.float32) for k, c in (("m", 1), ("q", 2))}
    G = train.generator(model)
    ca = jax.jit(lambda p, st_, m, q: G.apply({"params": p, "batch_stats": st_}, q, m, m,
                                              train=False)).lower(
        st.g_params, st.g_stats, x["m"], x["q"]).cost_analysis()
    return float((ca[0] if isinstance(ca, list | tuple) else ca)["flops"])


def plan() -> dict:
    """Per arm: its step's FLOPs, the steps that spend A's budget (a multiple of 30, so its
    thirds are whole steps), its inference FLOPs and parameter count."""
    f_a = step_flops(*ARMS["A"][1:])
    out = {}
    for arm, (what, model, hyper) in ARMS.items():
        f = step_flops(model, hyper)
        steps = int(round(BUDGET_STEPS_A * f_a / f / 30)) * 30
        st = jax.eval_shape(lambda k, m=model, h=hyper: train.init_state(k, m, h),
                            jax.random.key(0))
        out[arm] = dict(what=what, step_gflop=f / 1e9, steps=steps, budget_tflop=steps * f / 1e12,
                        infer_gflop=forward_flops(model, hyper) / 1e9,
                        g_params=train.param_count(st.g_params),
                        model=model.to_json(), hyper=dataclasses.asdict(hyper))
    return out


def chain_cells(free_BxSxS, start_BxSxS, goal_BxSxS) -> np.ndarray:
    """[B] the fewest cells of a 4-connected chain of free cells from the start disk to the
    goal disk (-1: none), by breadth-first rounds; ``path_cost`` needs one round fewer."""
    reach = start_BxSxS & free_BxSxS
    cells = np.full(len(reach), -1)
    r = 1
    while True:
        cells[(cells < 0) & (reach & goal_BxSxS).any(axis=(1, 2))] = r
        grow = reach.copy()
        grow[:, 1:] |= reach[:, :-1]
        grow[:, :-1] |= reach[:, 1:]
        grow[:, :, 1:] |= reach[:, :, :-1]
        grow[:, :, :-1] |= reach[:, :, 1:]
        grow &= free_BxSxS
        if (cells >= 0).all() or np.array_equal(grow, reach):
            return cells
        reach, r = grow, r + 1


def calibrate(data_dir: str) -> dict:
    """Arm E's two settings, measured: the chain lengths of every training problem (the rounds
    ``PATH_ITERS`` must cover), and, on each training seed's first batch at initialisation,
    the norm of G's gradient of the pixel term (at its weight) and of the path term at weight
    1 (``PATH_WEIGHT`` is their ratio, rounded)."""
    from rgm_jax import data as data_lib
    from rgm_jax.encodings import state_images

    d = data_lib.load(data_dir, "train")
    r = train_loop.RunConfig().disk_radius
    size = d["heuristic"].shape[-1]
    q = state_images(d["start"] * float(d["scale"]), d["goal"] * float(d["scale"]), size, r)
    cells = chain_cells(~d["maps_model"], q[..., 0] > 0.5, q[..., 1] > 0.5)
    _, model, hyper = ARMS["E"]
    step = jax.jit(train.train_step)
    norms = {}
    for seed in SEEDS:
        k_init, k_data, _ = jax.random.split(jax.random.key(seed), 3)
        batch = next(data_lib.batches(d, k_data, BATCH, disk_radius=r))
        for term, hp in (("pixel", dataclasses.replace(hyper, path_weight=0.0)),
                         ("path", dataclasses.replace(hyper, pixel_weight=0.0, path_weight=1.0))):
            _, m = step(train.init_state(k_init, model, hp), batch)
            norms.setdefault(term, []).append(float(m["g_grad_norm"]))
    return dict(problems=len(cells), no_chain=int((cells < 0).sum()),
                max_cells=int(cells.max()), median_cells=float(np.median(cells[cells >= 0])),
                beyond=int((cells - 1 > PATH_ITERS).sum()),
                pixel_grad_norm=norms["pixel"], path_grad_norm=norms["path"],
                weight_by_rule=float(np.mean(norms["pixel"]) / np.mean(norms["path"])))


def run_config(steps: int, seed: int) -> train_loop.RunConfig:
    # saved every sixth, so a killed run loses little; the thirds are the scored points
    return train_loop.RunConfig(steps=steps, batch_size=BATCH, seed=seed, save_every=steps // 6,
                                keep=10, eval_every=steps // 10, figure_every=steps // 3,
                                eval_problems=64)


def cmd_plan(a) -> None:
    p, cal = plan(), calibrate(a.data)
    write_json_atomic(OUT / "arms.json", to_json(dict(arms=p, budget_steps_a=BUDGET_STEPS_A,
                                                      batch=BATCH, path_calibration=cal,
                                                      machine=machine.one_line())))
    md = [f"Every arm trains to the compute of the shipped recipe's {BUDGET_STEPS_A} steps at "
          f"batch {BATCH} (XLA's FLOP count of the lowered train step), two seeds "
          f"{SEEDS}, checkpoints at a third, two thirds and all of it.", "",
          "| arm | what | step GFLOP | steps | training TFLOP | inference GFLOP / problem | "
          "G params |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for arm, r in p.items():
        md.append(f"| {arm} | {r['what']} | {r['step_gflop']:.2f} | {r['steps']} | "
                  f"{r['budget_tflop']:.1f} | {r['infer_gflop']:.2f} | {r['g_params']:,} |")
    md += ["", f"Arm E's path term. Its rounds, {PATH_ITERS}: the shortest free chain from start "
           f"disk to goal disk of the {cal['problems']:,} training problems has at most "
           f"{cal['max_cells']} cells (median {cal['median_cells']:.0f}; {cal['no_chain']} with "
           f"none); {cal['beyond']} need more than {PATH_ITERS} rounds (the term is 0 on "
           f"them, with no gradient). Its weight, "
           f"{PATH_WEIGHT:g}: at initialisation, on each seed's first batch, G's gradient norm "
           f"of the pixel term is {' / '.join(f'{x:.0f}' for x in cal['pixel_grad_norm'])} and "
           f"of the path term at weight 1 "
           f"{' / '.join(f'{x:.1f}' for x in cal['path_grad_norm'])}: a ratio of "
           f"{cal['weight_by_rule']:.1f}."]
    write_text_atomic(OUT / "arms.md", "\n".join(md) + "\n")
    print("\n".join(md))


def cmd_train(a) -> None:
    arms = json.loads((OUT / "arms.json").read_text())["arms"]
    _, model, hyper = ARMS[a.arm]
    out = RUNS / f"{a.arm}_s{a.seed}"
    train_loop.fit(run_config(arms[a.arm]["steps"], a.seed), model, hyper, a.data, out,
                   resume=(out / "config.json").exists(), progress=False, devices=1)


# ----------------------------------------------------------------------------------------
# Scoring
# ----------------------------------------------------------------------------------------


def sample(data_dir: str, name: str) -> tuple[ProblemSet, np.ndarray]:
    sets = eval_suite.dataset_sets(data_dir, PER_FAMILY, "val", maps=SAMPLES[name])
    cat = lambda k: np.concatenate([getattr(s, k) for s in sets.values()])  # noqa: E731
    fam = np.concatenate([[f] * len(s) for f, s in sets.items()])
    return ProblemSet(occ=cat("occ"), start=cat("start"), goal=cat("goal"),
                      oracle=cat("oracle")), fam


def eval_config(rule: dict) -> evaluate.EvalConfig:
    return evaluate.EvalConfig(seeds=EVAL_SEEDS, ompl_problems=0,
                               heuristic_prob=rule["heuristic_prob"],
                               fallback_after=rule["fallback_after"])


def _cache(tag: dict) -> Path:
    h = hashlib.sha256(json.dumps(tag, sort_keys=True, default=str).encode()).hexdigest()[:16]
    return OUT / "runs" / f"{h}.npz"


def cached_runs(tag: dict, plan_fn) -> tuple[Runs, dict]:
    """``plan_fn() -> (Runs, extra arrays)``, or what an earlier call with this ``tag`` left."""
    path = _cache(tag)
    if path.exists():
        with np.load(path) as z:
            runs = Runs(first_iter=z["first_iter"], first_cost=z["first_cost"],
                        final_cost=z["final_cost"], success=z["success"], hit=z["hit"],
                        iter_s=z["iter_s"])
            return runs, {k[2:]: z[k] for k in z.files if k.startswith("x_")}
    runs, extra = plan_fn()
    write_npz_atomic(path, dict(first_iter=runs.first_iter, first_cost=runs.first_cost,
                                final_cost=runs.final_cost, success=runs.success,
                                hit=runs.hit, iter_s=runs.iter_s,
                                tag=np.array(json.dumps(tag, sort_keys=True, default=str)),
                                **{f"x_{k}": v for k, v in extra.items()}))
    return runs, extra


def baseline(data_dir: str, name: str, cfg: evaluate.EvalConfig, ps: ProblemSet,
             method: str = "rrt_star"):
    """A method that depends on no model on a sample (RRT*, or HRRT* on the dataset's oracle),
    and the optima. RRT*'s runs do not depend on the sampling rule: its cache tag leaves the
    rule out, so every rule shares them."""
    key = jax.random.key(0)
    state, meta = checkpoint.load("checkpoints/small")  # for its input size only
    if method == "rrt_star":
        cfg = dataclasses.replace(cfg, heuristic_prob=0.0, fallback_after=None)

    def go():
        res = evaluate.evaluate_problems(state, ps, key, cfg=cfg, methods=(method,),
                                         disk_radius=checkpoint.disk_radius(meta))
        return res.runs[method], dict(opt=res.opt_cost, map_id=res.map_id)

    runs, x = cached_runs(dict(data=data_dir, sample=name, cfg=dataclasses.asdict(cfg),
                               method=method), go)
    return runs, x["opt"], x["map_id"]


def params_digest(state: train.TrainState) -> str:
    """What fixes the generator's function: its parameters and BatchNorm statistics, bytes."""
    h = hashlib.sha256()
    for x in jax.tree.leaves((state.g_params, state.g_stats)):
        h.update(np.ascontiguousarray(x).tobytes())
    return h.hexdigest()[:16]


_SCORES = ("iou", "connected", "safe", "mass_on_obstacles")


def model_runs(spec: str, data_dir: str, name: str, cfg: evaluate.EvalConfig, ps: ProblemSet):
    state, meta = checkpoint.load_spec(spec)
    key = jax.random.key(0)
    dr = checkpoint.disk_radius(meta)

    def go():
        res = evaluate.evaluate_problems(state, ps, key, cfg=cfg, methods=("hrrt_star",),
                                         disk_radius=dr)
        return res.runs["hrrt_star"], {k: getattr(res.scores, k) for k in _SCORES}

    # the parameters' digest is in the tag, because a path and a step name a run that can be
    # trained again (runs/ is not kept between machines) and need not come out the same
    tag = dict(data=data_dir, sample=name, cfg=dataclasses.asdict(cfg), model=spec,
               step=int(meta["step"]), params=params_digest(state))
    _adopt_if_same(tag, lambda: evaluate.evaluate_problems(state, ps, key, cfg=cfg, methods=(),
                                                          disk_radius=dr).scores)
    return cached_runs(tag, go)


def _adopt_if_same(tag: dict, scores_fn) -> None:
    """Rows cached before the digest joined the tag carry no digest: one is taken for this
    model only if the model's heuristics score the same on every problem of the sample, to the
    bit (``mass_on_obstacles`` is a sum over the whole heuristic, so equal values leave no
    room for another function); otherwise it belonged to a model that is gone, and goes."""
    old = _cache({k: v for k, v in tag.items() if k != "params"})
    if _cache(tag).exists() or not old.exists():
        return
    s = scores_fn()
    with np.load(old) as z:
        arrays = {k: z[k] for k in z.files}
    same = all(np.array_equal(np.asarray(getattr(s, k)), arrays[f"x_{k}"]) for k in _SCORES
               if f"x_{k}" in arrays)
    verdict = ("scores the same: kept" if same else "does not score the same to the bit "
               "(another model, or this one on other hardware): dropped")
    print(f"{tag['model']}: the cached row without a digest {verdict}", flush=True)
    if same:
        arrays["tag"] = np.array(json.dumps(tag, sort_keys=True, default=str))
        write_npz_atomic(_cache(tag), arrays)
    old.unlink()


def problem_groups(base: Runs, fam, budget: int) -> dict[str, np.ndarray]:
    """[B] masks: all, seen and unseen families, mazes, hard problems (RRT*'s median first
    path past HARD_FIRST iterations, a run without one counting as the budget), unseen hard."""
    unseen = np.isin(fam, ("forest", "maze"))
    hard = np.nanmedian(np.where(np.isfinite(base.first_iter), base.first_iter, budget),
                        axis=0) > HARD_FIRST
    return {"all": np.ones(len(fam), bool), "seen": ~unseen, "unseen": unseen,
            "maze": fam == "maze", "hard": hard, "unseen hard": unseen & hard}


def row_stats(base: Runs, new: Runs, fam, map_id, budget: int, key) -> dict:
    """Speedups over RRT* (``problem_groups``), per-family success at 5 % and to a path."""
    out = {}
    for g, i in problem_groups(base, fam, budget).items():
        if not i.any():
            continue
        out[g] = dict(
            near=evaluate.speedup(base.hit_at(1.05)[:, i], new.hit_at(1.05)[:, i], key, budget,
                                  map_id_B=map_id[i]),
            first=evaluate.speedup(base.first_iter[:, i], new.first_iter[:, i], key, budget,
                                   map_id_B=map_id[i]))
    out["success_5pct"] = {f: dict(rrt=float(np.isfinite(base.hit_at(1.05)[:, fam == f]).mean()),
                                   new=float(np.isfinite(new.hit_at(1.05)[:, fam == f]).mean()))
                           for f in dict.fromkeys(fam)}
    out["success_first"] = dict(rrt=float(np.isfinite(base.first_iter).mean()),
                                new=float(np.isfinite(new.first_iter).mean()))
    out["success_first_family"] = {
        f: dict(rrt=float(np.isfinite(base.first_iter[:, fam == f]).mean()),
                new=float(np.isfinite(new.first_iter[:, fam == f]).mean()))
        for f in dict.fromkeys(fam)}
    return out


# The sampling rule's candidates and its rule (docs/model.md, "The model study"): of the rows
# whose success at 5 % is at most SUCCESS_TOL below RRT*'s on every family and whose pooled
# first-path success is at most FIRST_TOL below RRT*'s, the largest median speedup to 5 %.
RULE_PROBS = (0.3, 0.45, 0.6)
RULE_FALLBACKS = (None, 250, 500, 1000)
SUCCESS_TOL, FIRST_TOL = 0.02, 0.01


def rule_ok(st: dict) -> bool:
    fam_ok = all(v["new"] >= v["rrt"] - SUCCESS_TOL for v in st["success_5pct"].values())
    return fam_ok and st["success_first"]["new"] >= st["success_first"]["rrt"] - FIRST_TOL


def worst_deficit(st: dict) -> float:
    """How far HRRT*'s success at 5 % falls below RRT*'s on its worst family (< 0: below)."""
    return min(v["new"] - v["rrt"] for v in st["success_5pct"].values())


def choose_rule(rows: dict) -> str:
    ok = [k for k, r in rows.items() if r["ok"]]
    if ok:
        return max(ok, key=lambda k: rows[k]["all"]["near"].median or 0)
    return max(rows, key=lambda k: worst_deficit(rows[k]))


def rule_rows(a, name: str, grid) -> tuple[dict, int]:
    ps, fam = sample(a.data, name)
    rows = {}
    for p, fb in grid:
        cfg = eval_config(dict(heuristic_prob=p, fallback_after=fb))
        rrt, opt, map_id = baseline(a.data, name, cfg, ps)
        new, _ = model_runs(a.checkpoint, a.data, name, cfg,
                            dataclasses.replace(ps, opt_cost=opt))
        st = row_stats(rrt, new, fam, map_id, cfg.iterations, jax.random.key(1))
        rows[f"{p:g} / {fb}"] = dict(heuristic_prob=p, fallback_after=fb, ok=rule_ok(st), **st)
        print(p, fb, st["all"]["near"].median, rule_ok(st), flush=True)
    return rows, len(fam)


def cmd_rule(a) -> None:
    """On the selection sample: the grid and the choice (rule.json). On the confirmation
    sample (after the choice): the chosen rule beside the best row without a fallback, the
    fallback measured against the fixed heuristic_prob on problems that chose nothing."""
    if a.sample == "selection":
        rows, n = rule_rows(a, "selection", [(p, fb) for p in RULE_PROBS for fb in RULE_FALLBACKS])
        chosen = choose_rule(rows)
        extra = dict(chosen=chosen, admissible=any(r["ok"] for r in rows.values()),
                     rule=dict(heuristic_prob=rows[chosen]["heuristic_prob"],
                               fallback_after=rows[chosen]["fallback_after"]))
        stem = "rule"
    else:
        sel = json.loads((OUT / "rule.json").read_text())
        fixed = max((k for k, r in sel["rows"].items() if r["fallback_after"] is None),
                    key=lambda k: sel["rows"][k]["all"]["near"]["median"])
        grid = [(r["heuristic_prob"], r["fallback_after"])
                for r in (sel["rows"][sel["chosen"]], sel["rows"][fixed])]
        rows, n = rule_rows(a, a.sample, grid)
        extra = dict(chosen=sel["chosen"], rule=sel["rule"])
        stem = f"rule_{a.sample}"
    summ = to_json(dict(checkpoint=a.checkpoint, data=a.data, sample=a.sample, problems=n,
                        seeds=EVAL_SEEDS, rows=rows, machine=machine.one_line(), **extra))
    write_json_atomic(OUT / f"{stem}.json", summ)
    write_text_atomic(OUT / f"{stem}.md", rule_markdown(summ))
    print(rule_markdown(summ))


def _fmt(sp) -> str:
    return eval_report.fmt_speedup(sp)


def rule_markdown(summ: dict) -> str:
    md = [f"The sampling rule on the {summ.get('sample', 'selection')} sample "
          f"({summ['problems']} validation problems, "
          f"{summ['seeds']} seeds), `{summ['checkpoint']}`. Chosen: **{summ['chosen']}** "
          f"(heuristic_prob / fallback_after): the fastest to within 5 % (median) of the rows "
          f"within {SUCCESS_TOL * 100:.0f} points of RRT*'s success at 5 % on every family and "
          f"{FIRST_TOL * 100:.0f} of its first-path success.", "",
          "| heuristic_prob / fallback | 5 %, all | 5 %, unseen | first, all | first, hard | "
          "success 5 % (HRRT* / RRT*), worst family | first-path success | rule |",
          "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for k, r in summ["rows"].items():
        worst = min(r["success_5pct"].items(), key=lambda kv: kv[1]["new"] - kv[1]["rrt"])
        md.append(f"| {k} | {_fmt(r['all']['near'])} | {_fmt(r['unseen']['near'])} | "
                  f"{_fmt(r['all']['first'])} | {_fmt(r['hard']['first'])} | "
                  f"{worst[0]} {worst[1]['new']:.1%} / {worst[1]['rrt']:.1%} | "
                  f"{r['success_first']['new']:.1%} / {r['success_first']['rrt']:.1%} | "
                  f"{'ok' if r['ok'] else '-'} |")
    return "\n".join(md) + "\n"


def exports(arm: str, seed: int, final_only: bool = False) -> list[str]:
    """The run's checkpoints at its thirds (or at its full budget only), each exported once
    with recomputed statistics (as shipped)."""
    run = RUNS / f"{arm}_s{seed}"
    full = json.loads((run / "config.json").read_text())["run"]["steps"]
    steps = sorted(int(p.name) for p in (run / "checkpoints").iterdir()
                   if p.name.isdigit() and int(p.name) % (full if final_only else full // 3) == 0)
    return [str(exported(run, step)) for step in steps]


def exported(run: Path, step: int) -> Path:
    """``run``'s checkpoint at ``step`` exported beside it (``<run>_x<step>``) with its
    BatchNorm statistics recomputed over 64 training batches, as shipped; once."""
    dest = run.parent / f"{run.name}_x{step}"
    if not (dest / str(step)).exists():
        checkpoint.export(run, dest, step, transform=train_loop.recomputed_stats(run, 64))
    return dest


def scored_row(rrt: Runs, new: Runs, x: dict, fam, map_id, budget: int, key) -> dict:
    """A model's row: its heuristics' mean IoU and maze connectivity, and ``row_stats``."""
    return dict(iou=float(x["iou"].mean()),
                maze_connected=float(x["connected"][fam == "maze"].mean()),
                **row_stats(rrt, new, fam, map_id, budget, key))


def cmd_score(a) -> None:
    rule = json.loads((OUT / "rule.json").read_text())["rule"]
    cfg = eval_config(rule)
    ps, fam = sample(a.data, a.sample)
    rrt, opt, map_id = baseline(a.data, a.sample, cfg, ps)
    oracle, _, _ = baseline(a.data, a.sample, cfg, ps, "hrrt_star_oracle")
    ps = dataclasses.replace(ps, opt_cost=opt)
    key = jax.random.key(1)
    rows = [dict(arm="oracle", seed=None, step=None, **row_stats(rrt, oracle, fam, map_id,
                                                                   cfg.iterations, key))]
    for arm in ARMS:
        for seed in SEEDS:
            if not (RUNS / f"{arm}_s{seed}" / "checkpoints").exists():
                continue
            for spec in exports(arm, seed, a.final_only):
                new, x = model_runs(spec, a.data, a.sample, cfg, ps)
                st = scored_row(rrt, new, x, fam, map_id, cfg.iterations, key)
                step = int(spec.rsplit("_x", 1)[1])
                rows.append(dict(arm=arm, seed=seed, step=step, spec=spec, **st))
                print(arm, seed, step, st["all"]["near"].median, flush=True)
    summ = to_json(dict(sample=a.sample, data=a.data, problems=len(fam), seeds=EVAL_SEEDS,
                        rule=rule, rows=rows, machine=machine.one_line()))
    write_json_atomic(OUT / f"score_{a.sample}.json", summ)
    write_text_atomic(OUT / f"score_{a.sample}.md", score_markdown(summ))
    print(score_markdown(summ))


def score_markdown(summ: dict) -> str:
    md = [f"The {summ['sample']} sample: {summ['problems']} validation problems (64 a family "
          f"on maps {SAMPLES[summ['sample']]} of each family's 32), {summ['seeds']} planner "
          f"seeds, heuristic_prob {summ['rule']['heuristic_prob']}, fallback_after "
          f"{summ['rule']['fallback_after']}. Speedups of HRRT* over RRT* (median over "
          "problems, bootstrap interval over maps and runs).", "",
          "| arm | seed | step | 5 %, all | 5 %, unseen | 5 %, maze | first, all | first, hard | "
          "worst family at 5 % (HRRT* / RRT*) | IoU | maze connected |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in summ["rows"]:
        worst = min(r["success_5pct"].items(), key=lambda kv: kv[1]["new"] - kv[1]["rrt"])
        iou = f"{r['iou']:.3f}" if "iou" in r else "-"
        conn = f"{r['maze_connected']:.2f}" if "maze_connected" in r else "-"
        md.append(f"| {r['arm']} | {r['seed']} | {r['step']} | {_fmt(r['all']['near'])} | "
                  f"{_fmt(r['unseen']['near'])} | {_fmt(r['maze']['near'])} | "
                  f"{_fmt(r['all']['first'])} | {_fmt(r['hard']['first'])} | "
                  f"{worst[0]} {worst[1]['new']:.1%} / {worst[1]['rrt']:.1%} | "
                  f"{iou} | {conn} |")
    return "\n".join(md) + "\n"


# ----------------------------------------------------------------------------------------
# The decision (docs/model.md, "The model study": the rules were written before the runs)
# ----------------------------------------------------------------------------------------


def arm_scores(rows: list[dict], steps: dict) -> dict:
    """arm -> third (1, 2, 3) -> {seed: S, "score": geometric mean, "spread": |log ratio|}
    of the two seeds' median speedups to within 5 % over all problems."""
    out = {}
    for r in rows:
        if r["arm"] == "oracle" or r["step"] % (steps[r["arm"]] // 3):
            continue
        third = r["step"] // (steps[r["arm"]] // 3)
        out.setdefault(r["arm"], {}).setdefault(third, {})[r["seed"]] = r["all"]["near"]["median"]
    for thirds in out.values():
        for d in thirds.values():
            logs = [np.log(v) for k, v in d.items() if isinstance(k, int)]
            d["score"] = float(np.exp(np.mean(logs)))
            d["spread"] = float(np.ptp(logs)) if len(logs) > 1 else None
    return out


def beats(x: str, y: str, sel: dict, conf: dict) -> bool:
    """X beats Y at the full budget: on selection the log difference of their scores exceeds
    the larger seed spread, and on confirmation it has the same sign and half that size."""
    sx, sy = sel[x][3], sel[y][3]
    margin = max(sx["spread"] or 0.0, sy["spread"] or 0.0)
    d_sel = np.log(sx["score"]) - np.log(sy["score"])
    d_conf = np.log(conf[x][3]["score"]) - np.log(conf[y][3]["score"])
    return bool(d_sel > margin and d_conf >= margin / 2)


def decide(sel: dict, conf: dict, infer_gflop: dict) -> dict:
    arms = [a for a in ARMS if 3 in sel.get(a, {}) and 3 in conf.get(a, {})
            and len([k for k in sel[a][3] if isinstance(k, int)]) == len(SEEDS)]
    beaten = {y: [x for x in arms if x != y and beats(x, y, sel, conf)] for y in arms}
    survivors = [a for a in arms if not beaten[a]]
    combined = {a: float(np.sqrt(sel[a][3]["score"] * conf[a][3]["score"])) for a in arms}
    best = max(survivors, key=combined.get) if survivors else None
    level = [a for a in survivors if a == best or not beats(best, a, sel, conf)]
    cheapest = min(infer_gflop[a] for a in level) if level else None
    cheap = [a for a in level if infer_gflop[a] <= 1.1 * cheapest]
    ships = ("A" if "A" in cheap else min(cheap, key=lambda a: -combined[a])) if cheap else None
    seed = None
    if ships:
        seed = max(SEEDS, key=lambda k: np.log(sel[ships][3][k]) + np.log(conf[ships][3][k]))
    return dict(arms=arms, beaten_by=beaten, survivors=survivors, combined=combined, best=best,
                level_with_best=level, ships=ships, ships_seed=seed,
                test_reads=sorted(set(survivors) | {"A"}))


def cmd_report(a) -> None:
    plan_ = json.loads((OUT / "arms.json").read_text())["arms"]
    steps = {k: v["steps"] for k, v in plan_.items()}
    sel, conf = (arm_scores(json.loads((OUT / f"score_{n}.json").read_text())["rows"], steps)
                 for n in ("selection", "confirmation"))
    dec = decide(sel, conf, {k: v["infer_gflop"] for k, v in plan_.items()})
    summ = to_json(dict(selection=sel, confirmation=conf, decision=dec, steps=steps))
    write_json_atomic(OUT / "report.json", summ)
    md = ["Median speedup of HRRT* over RRT* to within 5 % (all 320 problems of a sample), per "
          "training seed and their geometric mean (the arm's score), at a third, two thirds "
          "and all of the compute (62.9 TFLOP of training). Rules: docs/model.md, \"The model "
          "study\".", "",
          "| arm | compute | selection: seed 0 / 1 | score (spread) | confirmation: seed 0 / 1 "
          "| score (spread) |", "| --- | --- | --- | --- | --- | --- |"]
    for arm in ARMS:
        for third in (1, 2, 3):
            cells = []
            for d in (sel, conf):
                x = d.get(arm, {}).get(third)
                if not x:
                    cells += ["-", "-"]
                    continue
                per = " / ".join(f"{x[k]:.2f}" if k in x else "-" for k in SEEDS)
                sp = "-" if x["spread"] is None else f"{x['spread']:.2f}"
                cells += [per, f"{x['score']:.2f} ({sp})"]
            md.append(f"| {arm} | {third}/3 | " + " | ".join(cells) + " |")
    md += ["", f"Beaten (by whom): {dec['beaten_by']}. Survivors: {dec['survivors']}. Best by "
           f"the combined score: {dec['best']}; level with it: {dec['level_with_best']}. "
           f"Ships: {dec['ships']} (seed {dec['ships_seed']}). The test split reads: "
           f"{dec['test_reads']}."]
    write_text_atomic(OUT / "report.md", "\n".join(md) + "\n")
    print("\n".join(md))


def issue_goals(pooled: dict, st: dict, maze_connected: float) -> dict:
    """Issue 38's four goals from the test read's pooled speedups as JSON (``shipped`` among them),
    the shipped model's ``row_stats`` and its maze heuristics' connectivity; each is judged
    on its point estimate, its interval shown beside it."""
    share = pooled["unseen near"]["pairs"]["shipped/oracle"]
    worst = min(st["success_5pct"].items(), key=lambda kv: kv[1]["new"] - kv[1]["rrt"])
    none = dict(median=None, ci95=(None, None))  # no hard problems in the group
    hard = pooled.get("unseen hard first", {}).get("speedup", {}).get("shipped", none)
    hard_all = pooled.get("hard first", {}).get("speedup", {}).get("shipped", none)
    return dict(
        share=dict(what="unseen: the gain to 5 % at least 90 % of the oracle's (ratio of log "
                        "speedups)",
                   measured=f"{share['log_ratio']:.2f} [{share['log_ci95'][0]:.2f}, "
                            f"{share['log_ci95'][1]:.2f}]",
                   met=bool(share["log_ratio"] >= 0.9)),
        success=dict(what="success at 5 % at the budget at most 2 points below RRT*'s on every "
                          "family",
                     measured=f"worst: {worst[0]} {worst[1]['new']:.1%} against "
                              f"{worst[1]['rrt']:.1%}",
                     met=all(v["new"] >= v["rrt"] - SUCCESS_TOL  # as rule_ok reads it
                             for v in st["success_5pct"].values())),
        hard=dict(what="unseen hard problems (RRT*'s median first path past "
                       f"{HARD_FIRST}): at least 1.5x to a first path",
                  measured=f"{_fmt(hard)} (all hard: {_fmt(hard_all)})",
                  met=bool((hard.get("median") or 0) >= 1.5)),
        maze=dict(what="maze heuristics 4-connected start to goal in at least 60 % of problems",
                  measured=f"{maze_connected:.1%}", met=bool(maze_connected >= 0.6)))


def cmd_test(a) -> None:
    """The test split, read once: the arms ``report`` names (survivors and A), both seeds at
    the full budget, at the rule, beside RRT* and the oracle; speedups per seed and pooled
    over seeds (three-level bootstrap), A against each, and the goals for the arm that ships."""
    from rgm_jax.evaluate import stats

    rule = json.loads((OUT / "rule.json").read_text())["rule"]
    dec = json.loads((OUT / "report.json").read_text())["decision"]
    steps = json.loads((OUT / "arms.json").read_text())["arms"]
    cfg = eval_config(rule)
    sets = eval_suite.dataset_sets(a.data, a.per_family, "test")
    cat = lambda k: np.concatenate([getattr(x, k) for x in sets.values()])  # noqa: E731
    fam = np.concatenate([[f] * len(x) for f, x in sets.items()])
    ps = ProblemSet(occ=cat("occ"), start=cat("start"), goal=cat("goal"), oracle=cat("oracle"))
    name = f"test{a.per_family}"
    rrt, opt, map_id = baseline(a.data, name, cfg, ps)
    oracle, _, _ = baseline(a.data, name, cfg, ps, "hrrt_star_oracle")
    ps = dataclasses.replace(ps, opt_cost=opt)
    key = jax.random.key(1)
    per_seed, runs, extra = [], {}, {}
    for arm in dec["test_reads"]:
        full = steps[arm]["steps"]
        for seed in SEEDS:
            spec = str(RUNS / f"{arm}_s{seed}_x{full}")
            new, x = model_runs(spec, a.data, name, cfg, ps)
            runs.setdefault(arm, []).append(new)
            extra[(arm, seed)] = x
            per_seed.append(dict(arm=arm, seed=seed,
                                 **scored_row(rrt, new, x, fam, map_id, cfg.iterations, key)))
    # the goals are the shipped model's: if A ships, the checkpoint that stays (docs/model.md),
    # v2, which is checkpoints/small_v2 since C shipped in its place
    ship = dec["ships"]
    ship_spec = ("checkpoints/small_v2" if ship == "A" else
                 str(RUNS / f"{ship}_s{dec['ships_seed']}_x{steps[ship]['steps']}"))
    shipped, x_ship = model_runs(ship_spec, a.data, name, cfg, ps)
    groups = problem_groups(rrt, fam, cfg.iterations)
    pooled = {}
    for g, i in groups.items():
        if not i.any():
            continue
        for target, it in (("near", lambda r: r.hit_at(1.05)), ("first", lambda r: r.first_iter)):
            news = {arm: np.stack([it(r)[:, i] for r in rs]) for arm, rs in runs.items()}
            news["oracle"] = it(oracle)[None, :, i]
            news["shipped"] = it(shipped)[None, :, i]
            sp, pairs = stats.seeded_speedups(it(rrt)[:, i], news, cfg.iterations,
                                              np.random.default_rng(0), map_id_B=map_id[i])
            pooled[f"{g} {target}"] = dict(speedup=sp, pairs={f"{x}/{y}": v for (x, y), v
                                                               in pairs.items()})
    st = row_stats(rrt, shipped, fam, map_id, cfg.iterations, key)
    goals = issue_goals(to_json(pooled), st, float(x_ship["connected"][fam == "maze"].mean()))
    summ = to_json(dict(data=a.data, split="test", per_family=a.per_family, problems=len(fam),
                        seeds=EVAL_SEEDS, rule=rule, decision=dec, per_seed=per_seed,
                        pooled=pooled, shipped=dict(spec=ship_spec, **st), goals=goals,
                        machine=machine.one_line()))
    write_json_atomic(OUT / "test.json", summ)
    md = [f"The test split, read once: {len(fam)} problems ({a.per_family} a family), "
          f"{EVAL_SEEDS} planner seeds, heuristic_prob {rule['heuristic_prob']}, fallback_after "
          f"{rule['fallback_after']}; per training seed, then both seeds pooled (bootstrap "
          "over training seeds, maps and runs).", "",
          "| arm | seed | 5 %, all | 5 %, unseen | 5 %, maze | first, hard | worst family at 5 % "
          "(HRRT* / RRT*) | maze connected |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in summ["per_seed"]:
        worst = min(r["success_5pct"].items(), key=lambda kv: kv[1]["new"] - kv[1]["rrt"])
        md.append(f"| {r['arm']} | {r['seed']} | {_fmt(r['all']['near'])} | "
                  f"{_fmt(r['unseen']['near'])} | {_fmt(r['maze']['near'])} | "
                  f"{_fmt(r['hard']['first'])} | {worst[0]} {worst[1]['new']:.1%} / "
                  f"{worst[1]['rrt']:.1%} | {r['maze_connected']:.2f} |")
    md += ["", "| group, target | " + " | ".join(list(runs) + ["oracle"]) + " | A over each |",
           "| --- | " + " | ".join("---" for _ in list(runs) + ["oracle"]) + " | --- |"]
    for k, v in summ["pooled"].items():
        cells = [_fmt(v["speedup"][m]) for m in list(runs) + ["oracle"]]
        vs = "; ".join(f"{y} {p['ratio']:.2f} [{p['ci95'][0]:.2f}, {p['ci95'][1]:.2f}]"
                       for y in runs if y != "A" and (p := v["pairs"].get(f"A/{y}")))
        md.append(f"| {k} | " + " | ".join(cells) + f" | {vs or '-'} |")
    md += ["", f"Issue 38's goals, for the shipped model (`{ship_spec}`) at the rule:", "",
           "| goal | measured | met |", "| --- | --- | --- |"]
    md += [f"| {g['what']} | {g['measured']} | {'yes' if g['met'] else 'no'} |"
           for g in goals.values()]
    write_text_atomic(OUT / "test.md", "\n".join(md) + "\n")
    print("\n".join(md))


def cmd_pilot(a) -> None:
    """A run outside the study (say, arm E at another path weight), its last checkpoint
    exported as the arms' are and scored on both validation samples at the rule, beside the
    arms' rows: for choosing what to try next, never for the study's decision."""
    run = Path(a.run)
    step = max(int(p.name) for p in (run / "checkpoints").iterdir() if p.name.isdigit())
    spec = exported(run, step)
    rule = json.loads((OUT / "rule.json").read_text())["rule"]
    cfg = eval_config(rule)
    rows = {}
    for name in SAMPLES:
        ps, fam = sample(a.data, name)
        rrt, opt, map_id = baseline(a.data, name, cfg, ps)
        new, x = model_runs(str(spec), a.data, name, cfg, dataclasses.replace(ps, opt_cost=opt))
        rows[name] = scored_row(rrt, new, x, fam, map_id, cfg.iterations, jax.random.key(1))
    cfg_run = json.loads((run / "config.json").read_text())
    summ = to_json(dict(run=str(run), step=step, config=cfg_run, rule=rule, rows=rows,
                        machine=machine.one_line()))
    stem = f"pilot_{run.name.removeprefix('pilot_')}"
    write_json_atomic(OUT / f"{stem}.json", summ)
    mc, hc = cfg_run["model"], cfg_run["hyper"]
    md = [f"A pilot outside the study: `{run}` at step {step} (T = {mc['T']}, adversarial "
          f"{mc['adversarial']}, path_iters {mc.get('path_iters', 0)}, path_weight "
          f"{hc.get('path_weight', 0.0)}, seed {cfg_run['run']['seed']}), scored as the arms are "
          "on both validation samples at the rule (`score_*.md` hold the arms). Not part of the "
          "decision.", "",
          "| sample | 5 %, all | 5 %, unseen | 5 %, maze | first, hard | IoU | maze connected |",
          "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in summ["rows"].items():
        md.append(f"| {name} | {_fmt(r['all']['near'])} | {_fmt(r['unseen']['near'])} | "
                  f"{_fmt(r['maze']['near'])} | {_fmt(r['hard']['first'])} | {r['iou']:.3f} | "
                  f"{r['maze_connected']:.2f} |")
    write_text_atomic(OUT / f"{stem}.md", "\n".join(md) + "\n")
    print("\n".join(md))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    pl = sub.add_parser("plan")
    tr = sub.add_parser("train")
    tr.add_argument("--arm", required=True, choices=tuple(ARMS))
    tr.add_argument("--seed", type=int, required=True, choices=SEEDS)
    ru = sub.add_parser("rule")
    # the rule was chosen with the model shipped then (v2), before any arm was scored
    ru.add_argument("--checkpoint", default="checkpoints/small_v2")
    ru.add_argument("--sample", default="selection", choices=tuple(SAMPLES))
    sc = sub.add_parser("score")
    sc.add_argument("--sample", required=True, choices=tuple(SAMPLES))
    sc.add_argument("--final-only", action="store_true",
                    help="only each run's full budget (what the decision reads; the thirds "
                         "draw the gain against compute)")
    sub.add_parser("report")
    pi = sub.add_parser("pilot")
    pi.add_argument("--run", required=True, help="a training run directory")
    te = sub.add_parser("test")
    te.add_argument("--per-family", type=int, default=128)
    for p in (pl, tr, ru, sc, te, pi):
        p.add_argument("--data", default=DATA)
    a = ap.parse_args()
    dict(plan=cmd_plan, train=cmd_train, rule=cmd_rule, score=cmd_score, report=cmd_report,
         test=cmd_test, pilot=cmd_pilot)[a.cmd](a)


if __name__ == "__main__":
    main()
