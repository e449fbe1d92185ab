"""``rgm-jax demo``: the whole pipeline in a few minutes on a CPU, written up as a report.

Builds the test problems of the families the model never trained on (forest, maze), loads the
shipped ``checkpoints/small`` (or trains a short run from scratch with ``train=True``), draws
its heuristics, runs RRT*, HRRT* with the model's heuristic and HRRT* with the ground truth
(the oracle) on every problem and seed in one batched call per method, and writes
``report.md``, ``summary.json`` and the figures into ``out``.

The demo's test problems are the small dataset's own (same seed, same per-map keys), so its
numbers are a slice of ``rgm-jax eval``'s on the unseen group.
"""

from __future__ import annotations

import dataclasses
import datetime
import time
from pathlib import Path

import jax
import numpy as np

from rgm_jax import data, evaluate, machine
from rgm_jax.data import maps
from rgm_jax.evaluate import report as eval_report
from rgm_jax.evaluate import suite as eval_suite
from rgm_jax.evaluate.results import SetResult
from rgm_jax.io_utils import to_json, write_json_atomic, write_text_atomic

SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints" / "small"
METHODS = ("rrt_star", "hrrt_star", "hrrt_star_oracle")
LABELS = {"rrt_star": "RRT*", "hrrt_star": "HRRT* (model)", "hrrt_star_oracle":
          "HRRT* (ground truth)"}


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    per_family: int = 16  # test problems per unseen family (all of the demo's)
    seeds: int = 8  # runs per problem and method
    iterations: int = 3000
    tree_iterations: int = 600  # the tree pictures: where each planner put its nodes early on
    featured: int = 2  # problems per family drawn with their trees
    # runs stop within 5 % of the optimum, as the evaluation's (EvalConfig.stop_at_target);
    # False: every run makes the whole budget (the convergence figure below 5 %)
    full_runs: bool = False
    train_steps: int = 300  # with train=True
    seed: int = 0
    preset: str = "small"  # data, model and run presets (tests use "tiny")

    def __post_init__(self):
        for f in ("per_family", "seeds", "iterations", "tree_iterations", "featured",
                  "train_steps"):
            if not isinstance(getattr(self, f), int) or getattr(self, f) < 1:
                raise ValueError(f"DemoConfig.{f}={getattr(self, f)!r}: a positive int")
        if self.iterations % 100:
            raise ValueError(f"DemoConfig.iterations={self.iterations}: a multiple of 100")
        if self.preset not in data.PRESETS:
            raise ValueError(f"DemoConfig.preset={self.preset!r}: one of {sorted(data.PRESETS)}")


def dataset_config(train: bool, preset: str = "small") -> data.DatasetConfig:
    """The first two test maps of each unseen family of the small preset (all families with
    ``train``, whose held-out evaluation needs the seen ones), plus, with ``train``, a tenth of
    its training maps. The same per-map keys, so the same maps and problems as the small
    dataset's (the ground truth is recomputed, with other random streams)."""
    # The demo stays on the data of the shipped checkpoint (small_v1): its first test maps,
    # and a tenth of its 79 training maps.
    small = data.PRESETS["small_v1" if preset == "small" else preset]
    split = maps.MapSplit()
    test = tuple(dataclasses.replace(p, maps=min(p.maps, 2)) for p in small.parts
                 if p.split == "test" and (train or p.family in split.unseen))
    trn = tuple(dataclasses.replace(p, maps=max(1, p.maps // 10))
                for p in small.parts if p.split == "train") if train else ()
    name = "demo-train" if train else "demo"
    return dataclasses.replace(small, name=f"{name}-{preset}", parts=trn + test)


def _train(data_dir: Path, out: Path, cfg: DemoConfig, progress: bool):
    from rgm_jax import train
    from rgm_jax.train import loop as train_loop

    steps = cfg.train_steps
    run = dataclasses.replace(train_loop.RUN_PRESETS[cfg.preset], steps=steps, seed=cfg.seed,
                              save_every=steps, eval_every=steps, figure_every=steps)
    model = train.PRESETS[cfg.preset]
    # a rerun of the same demo continues (or just reloads) its run instead of refusing it
    res = train_loop.fit(run, model, train.HYPER_PRESETS[cfg.preset], data_dir, out,
                         resume=(out / "config.json").exists(), progress=progress)
    return res["state"], dict(step=res["step"], run=dataclasses.asdict(run))


def run_demo(out, *, train: bool = False, checkpoint=None, cfg: DemoConfig = DemoConfig(),
             progress: bool = True) -> dict:
    """Run the demo into ``out`` (created; its data and run folders are reused by a rerun).
    Returns the summary written to ``out/summary.json``."""

    from rgm_jax import viz
    from rgm_jax.train import checkpoint as ckpt

    path = Path(checkpoint) if checkpoint else SHIPPED
    if not train and not path.exists():  # before minutes of data building, not after
        raise FileNotFoundError(f"{path}: no checkpoint there (the shipped one lives in the "
                                "repository's checkpoints/small); pass --checkpoint DIR or "
                                "--train")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    times = {}
    t0 = time.perf_counter()
    dcfg = dataset_config(train, cfg.preset)
    data_dir = out / dcfg.name
    data.build(dcfg, data_dir, progress=progress)
    times["data_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rule = {}  # the sampling rule a checkpoint ships with (a run trained here has none)
    if train:
        state, meta = _train(data_dir, out / "run", cfg, progress)
        source = f"trained here for {meta['step']} steps ({out / 'run'})"
    else:
        state, meta = ckpt.load(path)
        rule = ckpt.sampling_rule(path)
        source = f"{path} (step {meta['step']})"
    times["model_s"] = time.perf_counter() - t0
    radius = ckpt.disk_radius(meta)

    sets = {f: s for f, s in eval_suite.dataset_sets(data_dir, cfg.per_family).items()
            if s.group == "unseen"}
    fams = list(sets)
    ecfg = evaluate.EvalConfig(seeds=cfg.seeds, iterations=cfg.iterations, seed=cfg.seed,
                               ompl_problems=0, **rule)
    if cfg.full_runs:
        ecfg = dataclasses.replace(ecfg, stop_at_target=None)

    t0 = time.perf_counter()
    summ, raw = eval_suite.run(state, sets, ecfg, disk_radius=radius, methods=METHODS,
                               progress=progress)
    times["plan_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    res = SetResult.concat([raw[f] for f in fams])
    cat = lambda k: np.concatenate([getattr(sets[f], k) for f in fams])  # noqa: E731
    occ, start, goal, oracle = cat("occ"), cat("start"), cat("goal"), cat("oracle")
    fam_of = np.concatenate([[f] * len(sets[f]) for f in fams])
    figures = _figures(out, occ, start, goal, res, oracle, fam_of, fams, cfg, viz,
                       ecfg.stop_at_target, rule)
    times["figures_s"] = time.perf_counter() - t0
    summary = to_json(dict(
        date=datetime.datetime.now().isoformat(timespec="seconds"),
        machine=machine.describe(),
        model=source, step=meta["step"], families=fams, problems=len(res),
        config=dataclasses.asdict(cfg) | dict(heuristic_prob=ecfg.heuristic_prob,
                                              fallback_after=ecfg.fallback_after),
        all=summ.groups["unseen"], per_family=summ.families, times=times, figures=figures))
    write_json_atomic(out / "summary.json", summary)
    write_text_atomic(out / "report.md", report(summary))  # the old report or the new one
    return summary


def _figures(out, occ, start, goal, res, oracle, fam_of, fams, cfg, viz,
             stop_at: float | None, rule: dict) -> list[str]:
    from rgm_jax.planner import plan_batch

    idx = np.concatenate([np.flatnonzero(fam_of == f)[:cfg.featured] for f in fams])
    trees = {}
    for m in ("rrt_star", "hrrt_star"):
        pc = evaluate.planner_config(m, evaluate.EvalConfig(iterations=cfg.tree_iterations,
                                                            stop_at_target=None, **rule))
        pc = pc.replace(keep_tree=True, max_path=None, record_every=cfg.tree_iterations)
        h = res.heuristic[idx] if pc.uses_heuristic else None
        trees[m] = jax.device_get(plan_batch(occ[idx], start[idx], goal[idx], h,
                                             jax.random.split(jax.random.key(cfg.seed + 7),
                                                              len(idx)), pc))
    viz.save_demo_trees(out / "trees.png", occ[idx], start[idx], goal[idx],
                        res.heuristic[idx], trees, [f"{fam_of[b]} #{b}" for b in idx],
                        [LABELS[m] for m in trees], cfg.tree_iterations)
    viz.save_convergence(out / "convergence.png",
                         {LABELS[m]: r.cost_curve / res.opt_cost[None, :, None]
                          for m, r in res.runs.items()},
                         cfg.iterations, stop_at)
    panels = {title: {LABELS[m]: {f: k(r)[:, fam_of == f].ravel() for f in fams}
                      for m, r in res.runs.items()}
              for title, k in (("first solution", lambda r: r.first_iter),
                               ("within 5 % of the optimum", lambda r: r.near_optimal))}
    viz.save_iteration_boxes(out / "boxes.png", panels, cfg.iterations)
    viz.save_four_maps(out / "heuristics.png", occ[idx], start[idx], goal[idx],
                       res.heuristic[idx], oracle[idx], [f"{fam_of[b]} #{b}" for b in idx])
    return ["heuristics.png", "trees.png", "convergence.png", "boxes.png"]


def report(s: dict) -> str:
    """``report.md`` from the summary."""
    a, h = s["all"], s["all"]["heuristic"]
    c = s["config"]
    fs = lambda m, f: eval_report.fmt_speedup(a["methods"][m].get(f))  # noqa: E731
    lines = [
        "# rgm-jax demo", "",
        f"{s['date']}, {machine.one_line(s['machine'])}. Model: {s['model']}.", "",
        f"{s['problems']} test problems of the families the model never trained on "
        f"({', '.join(s['families'])}), {c['seeds']} seeds each, {c['iterations']} iterations; "
        f"HRRT* samples the heuristic with probability {c['heuristic_prob']}"
        + (f" until iteration {c['fallback_after']} without a path"
           if c.get("fallback_after") is not None else "") + ". Runs that miss the "
        "budget count as reaching it there (censored): speedup = median over problems of "
        "(RRT*'s restricted mean iterations / the method's), 95 % bootstrap interval over "
        "maps and runs; success = share of runs within the budget.", "",
        "| method | restricted mean iterations to a first path | to within 5 % | "
        "first-solution speedup | within-5 % speedup | success first / 5 % |",
        "| --- | --- | --- | --- | --- | --- |"]
    for m, r in a["methods"].items():
        sp = ("-", "-") if m == "rrt_star" else (fs(m, "first_solution_speedup"),
                                                 fs(m, "near_optimal_speedup"))
        ok = r["success_at_budget"]
        lines.append(f"| {LABELS[m]} | {r['restricted_mean_first_iter']:.0f} | "
                     f"{r['restricted_mean_near_optimal_iter']:.0f} | {sp[0]} | {sp[1]} | "
                     f"{ok['first']:.2f} / {ok['near_optimal']:.2f} |")
    lines += [
        "", f"The model's heuristics: IoU with the ground truth {h['iou']:.2f}, "
        f"{h['mass_on_obstacles']:.1%} of their mass on obstacles, safe (no cell above 0.5 on "
        f"an obstacle) {h['safe']:.0%}, connected start to goal {h['connected']:.0%}, "
        f"efficient (safe, connected and faster to 5 %) {h['efficient']:.0%}.", "",
        "Per family:", "", "| family | IoU | HRRT* first | HRRT* 5 % | oracle first | "
        "oracle 5 % |", "| --- | --- | --- | --- | --- | --- |"]
    for f, r in s["per_family"].items():
        g = lambda m, k, r=r: eval_report.fmt_speedup(r["methods"][m].get(k))  # noqa: E731
        lines.append(f"| {f} | {r['heuristic']['iou']:.2f} | "
                     f"{g('hrrt_star', 'first_solution_speedup')} | "
                     f"{g('hrrt_star', 'near_optimal_speedup')} | "
                     f"{g('hrrt_star_oracle', 'first_solution_speedup')} | "
                     f"{g('hrrt_star_oracle', 'near_optimal_speedup')} |")
    captions = {
        "heuristics.png": "Top: the model's heuristic (yellow) on some of the problems; "
                          "bottom: the ground truth it was trained to draw.",
        "trees.png": f"RRT* and HRRT* after {c['tree_iterations']} iterations, same seed: the "
                     "tree (grey), the best path (green).",
        "convergence.png": "Best cost / exact optimum against iterations: median over every "
                           "problem and seed, shaded between the quartiles (a run without a "
                           "path yet counts as infinite; runs stop within 5 % of the optimum "
                           "unless the demo ran with --full-runs, so a curve at the dashed "
                           "line is at or below it).",
        "boxes.png": "Iterations to the first solution and to within 5 % of the optimum per "
                     "family (runs that never got there drawn at the budget).",
    }
    for f in s["figures"]:
        lines += ["", f"![{f}]({f})", "", captions[f]]
    tm = a.get("timing")
    if tm:
        lines += ["", f"The model takes {tm['inference_batch1_s'] * 1e3:.1f} ms a problem one at "
                  f"a time ({tm['inference_batched_s'] * 1e3:.1f} ms batched); against the "
                  "planner time it saves, HRRT* comes out "
                  f"{tm['net_saved_first_s'] * 1e3:+.1f} ms a problem to a first path and "
                  f"{tm['net_saved_near_optimal_s'] * 1e3:+.1f} ms to within 5 % (means; > 0 "
                  "is a gain; docs/evaluation.md)."]
    t = s["times"]
    lines += ["", f"Time: data {t['data_s']:.0f} s, model {t['model_s']:.0f} s, heuristics "
              f"and planning {t['plan_s']:.0f} s, figures {t['figures_s']:.0f} s. The full "
              "evaluation (every family, MPD, Informed RRT*, OMPL) is `rgm-jax eval`; its "
              "results are in experiments/RESULTS.md."]
    return "\n".join(lines) + "\n"
