"""``rgm-jax`` command line: thin wrappers that parse, validate, call the library, write files."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected X,Y (two numbers), got {text!r}") from e
    return x, y


def _load_heuristic(path: str) -> np.ndarray:
    from rgm_jax import mapio

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{path}: no such heuristic file")
    if p.suffix.lower() == ".npy":
        h = np.load(p, allow_pickle=False)
    else:
        from PIL import Image

        with Image.open(p) as im:
            h = np.asarray(im.convert("L"), np.float32) / 255.0
    if h.ndim != 2:
        raise mapio.MapFormatError(f"{path}: a heuristic must be 2-D [H, W], got {h.shape}")
    return h.astype(np.float32)


def cmd_plan(a: argparse.Namespace) -> int:
    import jax

    from rgm_jax import geometry, mapio, viz
    from rgm_jax.io_utils import json_float, write_json_atomic
    from rgm_jax.planner import PlannerConfig, plan

    occ = mapio.load_map(a.map)
    heur = _load_heuristic(a.heuristic) if a.heuristic else None
    alg = a.algorithm or ("hrrt_star" if heur is not None else "rrt_star")
    iters = -(-a.iterations // a.record_every) * a.record_every
    cfg = PlannerConfig(algorithm=alg, iterations=iters, step=a.step, record_every=a.record_every,
                        max_nodes=a.max_nodes or iters + 1, heuristic_prob=a.heuristic_prob,
                        goal_radius=a.goal_radius)
    opt = None
    if a.optimal:
        opt = geometry.optimal_cost(occ, np.array(a.start), np.array(a.goal))[0]
    res = jax.device_get(plan(occ, a.start, a.goal, heur, config=cfg, seed=a.seed,
                              opt_cost=opt))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    L = int(res.path_len)
    path = np.asarray(res.path[:L], np.float64)
    summary = {
        "success": bool(res.success),
        "cost": json_float(res.cost),
        "path": path.round(6).tolist(),
        "first_solution_iter": int(res.first_iter) if res.first_iter >= 0 else None,
        "first_solution_cost": json_float(res.first_cost),
        "iterations": cfg.iterations,
        "nodes": int(res.nodes),
        "collision_checks": int(res.n_checks),
        "optimal_cost": json_float(opt) if opt is not None else None,
        "map": str(a.map),
        "start": list(a.start),
        "goal": list(a.goal),
        "seed": a.seed,
        "config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
    }
    write_json_atomic(out / "result.json", summary)
    title = f"{alg}: " + (f"cost {float(res.cost):.2f}" if res.success else "no path")
    viz.save_plan_figure(out / "plan.png", occ, a.start, a.goal, tree=res.tree,
                         path_Px2=path if L else None, heuristic_HxW=heur, title=title)
    state = f"cost {float(res.cost):.3f}" if res.success else "no path found"
    first = f", first path at iteration {int(res.first_iter)}" if res.success else ""
    print(f"{alg} on {a.map}: {state}{first}, {int(res.nodes)} nodes; wrote {out}/result.json "
          "and plan.png")
    return 0


def cmd_bench_planner(a: argparse.Namespace) -> int:
    from rgm_jax.bench import run_planner_bench

    res = run_planner_bench(a.out, quick=a.quick, seed=a.seed)
    sp = res.get("speedup_vs_ompl", {})
    print(f"planner benchmark written to {a.out}/bench.json; speedup_vs_ompl: {sp}")
    return 0


def cmd_data_build(a: argparse.Namespace) -> int:
    import dataclasses
    import time

    from rgm_jax import data
    from rgm_jax.io_utils import write_json_atomic

    cfg = data.PRESETS[a.preset]
    if a.seed is not None:
        cfg = dataclasses.replace(cfg, seed=a.seed)
    t0 = time.perf_counter()
    man = data.build(cfg, a.out)
    # Beside the manifest, not in it: a resumed build takes another time for the same data.
    write_json_atomic(Path(a.out) / "build_time.json",
                      dict(wall_s=time.perf_counter() - t0, preset=cfg.name))
    kept = sum(c["kept"] for f in man["counts"].values() for c in f.values())
    dropped = sum(c["dropped"] for f in man["counts"].values() for c in f.values())
    print(f"dataset {cfg.name}: {kept} problems in {len(man['shards'])} shards "
          f"({dropped} dropped: ground truth failed); wrote {a.out}/manifest.json")
    return 0


def _setting(text: str) -> tuple[str, object]:
    k, sep, v = text.partition("=")
    if not sep or not k:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return k, json.loads(v)
    except json.JSONDecodeError:
        return k, v  # a bare string, e.g. noise=normal


def _coerce(name: str, old, v):
    """``v`` as the type of the field's current value ``old`` (None: anything)."""
    if isinstance(old, tuple) and isinstance(v, list):
        return tuple(v)
    ok = (old is None or isinstance(old, tuple) and isinstance(v, tuple)
          or isinstance(old, bool) and isinstance(v, bool)
          or not isinstance(old, bool) and isinstance(old, int) and type(v) is int
          or isinstance(old, float) and type(v) in (int, float)
          or isinstance(old, str) and isinstance(v, str))
    if not ok:
        raise ValueError(f"--set {name}={json.dumps(v)}: expected a {type(old).__name__} "
                         f"like the default {old!r}")
    return float(v) if isinstance(old, float) else v


def resolve_train_config(preset: str, sets: list[tuple[str, object]], **run_over):
    """The preset's (RunConfig, ModelConfig, Hyper) with ``--set NAME=VALUE`` applied to
    whichever of the three has a field NAME, then the explicit run flags."""
    import dataclasses

    from rgm_jax import train, train_loop

    parts = {"run": train_loop.RUN_PRESETS[preset], "model": train.PRESETS[preset],
             "hyper": train.HYPER_PRESETS[preset]}
    for k, v in sets:
        owner = [n for n, c in parts.items() if k in {f.name for f in dataclasses.fields(c)}]
        if not owner:
            raise ValueError(f"--set {k}=...: no run, model or hyperparameter field {k!r}")
        c = parts[owner[0]]
        parts[owner[0]] = dataclasses.replace(c, **{k: _coerce(k, getattr(c, k), v)})
    run = dataclasses.replace(parts["run"], **{k: v for k, v in run_over.items() if v is not None})
    return run, parts["model"], parts["hyper"]


def cmd_train(a: argparse.Namespace) -> int:
    from rgm_jax import train_loop

    run, model, hyper = resolve_train_config(
        a.preset, a.set or [], steps=a.steps, batch_size=a.batch_size, seed=a.seed,
        save_every=a.save_every)
    try:
        res = train_loop.fit(run, model, hyper, a.data, a.out, resume=a.resume,
                             progress=not a.no_progress)
    except train_loop.NonFiniteLoss as e:
        print(f"rgm-jax train: stopped: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt as e:
        print(f"rgm-jax train: {e}", file=sys.stderr)
        return 130
    ev = res["eval"]
    iou = f", held-out IoU of h_T {ev['iou_t'][-1]:.3f}" if ev else ""
    print(f"trained {model.name} to step {res['step']} ({res['samples_per_s']:.1f} samples/s)"
          f"{iou}; wrote {a.out}/metrics.jsonl, config.json, checkpoints/, figures/")
    return 0


def cmd_eval(a: argparse.Namespace) -> int:
    import jax

    from rgm_jax import checkpoint, eval_suite, evaluate
    from rgm_jax.io_utils import write_json_atomic

    state, meta = checkpoint.load(a.checkpoint)
    cfg = evaluate.EvalConfig(seeds=a.seeds, iterations=a.iterations, seed=a.seed,
                              heuristic_prob=a.heuristic_prob)
    sets = eval_suite.dataset_sets(a.data, a.per_family) if a.data else {}
    if a.mpd:
        sets |= eval_suite.mpd_sets(a.mpd, a.per_family, jax.random.key(a.seed),
                                    state.config.size)
    if not sets:
        raise ValueError("nothing to evaluate: pass --data and/or --mpd")
    radius = (meta.get("run") or {}).get("disk_radius", 2.0)
    summ, raw = eval_suite.run(state, sets, cfg, disk_radius=radius,
                               progress=not a.no_progress)
    summ["checkpoint"] = dict(path=str(a.checkpoint), step=meta["step"],
                              model=meta["model"]["name"])
    out = Path(a.out)
    write_json_atomic(out / "eval.json", summ)
    (out / "eval.md").write_text(eval_suite.markdown(summ))
    from rgm_jax import viz

    viz.save_speedup_boxes(out / "eval_speedups.png", eval_suite.per_problem_speedups(raw),
                           title=f"{meta['model']['name']} step {meta['step']}: HRRT* vs RRT*")
    for g, r in summ["groups"].items():
        fs, ns = r["first_solution_speedup"], r["near_optimal_speedup"]
        print(f"{g}: HRRT* / RRT* iterations, first solution x{fs['median']}, within 5 % "
              f"x{ns['median']}; safe and connected {r['heuristic']['safe_and_connected']:.2f}")
    print(f"wrote {out}/eval.json, eval.md and eval_speedups.png")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from rgm_jax.planner.config import ALGORITHMS

    p = argparse.ArgumentParser(prog="rgm-jax", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)

    pl = sub.add_parser("plan", help="plan on one map (PNG, .npy, .npz or MovingAI .map)")
    pl.add_argument("--map", required=True)
    pl.add_argument("--start", required=True, type=_point, help="X,Y in cells")
    pl.add_argument("--goal", required=True, type=_point, help="X,Y in cells")
    pl.add_argument("--heuristic", help=".npy or image, any resolution; implies hrrt_star")
    pl.add_argument("--out", required=True)
    pl.add_argument("--algorithm", choices=ALGORITHMS)
    pl.add_argument("--iterations", type=int, default=5000)
    pl.add_argument("--step", type=float, default=5.0)
    pl.add_argument("--goal-radius", type=float, default=1.5)
    pl.add_argument("--heuristic-prob", type=float, default=0.6)
    pl.add_argument("--max-nodes", type=int, help="default: iterations + 1 (never full)")
    pl.add_argument("--record-every", type=int, default=100)
    pl.add_argument("--seed", type=int, default=0)
    pl.add_argument("--optimal", action="store_true",
                    help="also compute the exact optimal cost (visibility graph)")
    pl.set_defaults(fn=cmd_plan)

    da = sub.add_parser("data", help="datasets")
    dsub = da.add_subparsers(dest="what", required=True)
    db = dsub.add_parser("build", help="build (or resume building) a dataset")
    db.add_argument("--preset", choices=("tiny", "small", "paper"), required=True)
    db.add_argument("--out", required=True)
    db.add_argument("--seed", type=int)
    db.set_defaults(fn=cmd_data_build)

    tr = sub.add_parser("train", help="train the RGM on a dataset (rgm-jax data build)")
    tr.add_argument("--preset", choices=("tiny", "small", "paper"), required=True)
    tr.add_argument("--data", required=True, help="dataset directory (with manifest.json)")
    tr.add_argument("--out", required=True, help="run directory")
    tr.add_argument("--steps", type=int)
    tr.add_argument("--batch-size", type=int)
    tr.add_argument("--seed", type=int)
    tr.add_argument("--save-every", type=int)
    tr.add_argument("--set", action="append", type=_setting, metavar="NAME=VALUE",
                    help="override a run, model or hyperparameter field, e.g. lr_g=1e-4, "
                    "saturating=false, pixel_weight=1 (repeatable)")
    tr.add_argument("--resume", action="store_true", help="continue the run in --out")
    tr.add_argument("--no-progress", action="store_true")
    tr.set_defaults(fn=cmd_train)

    ev = sub.add_parser("eval", help="heuristic quality and HRRT* vs RRT* on test problems")
    ev.add_argument("--checkpoint", "--run", dest="checkpoint", required=True,
                    help="a run or checkpoint directory")
    ev.add_argument("--data", help="dataset directory: its test split, every family")
    ev.add_argument("--mpd", help="directory of MPD .npz files (their test split)")
    ev.add_argument("--out", required=True)
    ev.add_argument("--per-family", type=int, default=32)
    ev.add_argument("--seeds", type=int, default=8)
    ev.add_argument("--iterations", type=int, default=4000)
    ev.add_argument("--heuristic-prob", type=float, default=0.6)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--no-progress", action="store_true")
    ev.set_defaults(fn=cmd_eval)

    be = sub.add_parser("bench", help="benchmarks")
    bsub = be.add_subparsers(dest="what", required=True)
    bp = bsub.add_parser("planner", help="batched planner vs OMPL and a NumPy RRT*")
    bp.add_argument("--out", default="experiments/results")
    bp.add_argument("--quick", action="store_true")
    bp.add_argument("--seed", type=int, default=0)
    bp.set_defaults(fn=cmd_bench_planner)
    return p


def main(argv: list[str] | None = None) -> int:
    from rgm_jax.distributed import split_cpu_into_devices

    split_cpu_into_devices()  # before jax loads: plan_batch then shards over every core
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except (ValueError, FileNotFoundError) as e:
        print(f"rgm-jax {args.cmd}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
