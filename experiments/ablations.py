"""Ablations none of the published work reports side by side, at one short training budget.

From the same seed and for the same ``--steps``, the small model is trained as configured
and with one change each: T = 1 (no recurrence), G trained against one discriminator (D1,
the safety one, only), and the near-optimal corridor as ground truth instead of rrt50 (a
dataset built with ``gt.method = "corridor"``, same maps and problems). Each is scored on the
same test problems of every family (IoU against rrt50, safety, connectivity) and planned
with (HRRT* against the same RRT* runs). Writes results/ablations.{json,md}.

    python experiments/ablations.py --data data/small [--steps 600]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

from rgm_jax.machine import split_cpu_into_devices

split_cpu_into_devices()  # before jax loads: plan_batch shards the problems over every core

import jax  # noqa: E402
import numpy as np  # noqa: E402

from rgm_jax import data, evaluate, train  # noqa: E402
from rgm_jax.evaluate import report as eval_report  # noqa: E402
from rgm_jax.evaluate import suite as eval_suite  # noqa: E402
from rgm_jax.io_utils import to_json, write_json_atomic  # noqa: E402
from rgm_jax.train import infer  # noqa: E402
from rgm_jax.train import loop as train_loop  # noqa: E402

VARIANTS = {  # name -> (model overrides, hyper overrides, ground truth)
    "small as configured (T=3, D1 + D2, rrt50)": ({}, {}, "rrt50"),
    "T = 1": ({"T": 1}, {}, "rrt50"),
    "G against D1 only": ({}, {"d2_weight": 0.0}, "rrt50"),
    "corridor ground truth": ({}, {}, "corridor"),
}


def corridor_dataset(rrt50_dir: Path, out: Path) -> Path:
    """The rrt50 dataset's maps and problems with the corridor as ground truth (its own build:
    the same seed and problem sampling, so the same maps and starts; a problem rrt50 dropped
    may be kept here)."""
    base = data.PRESETS[data.open(rrt50_dir).name]
    gt = dataclasses.replace(base.gt, method="corridor")
    data.build(dataclasses.replace(base, name=f"{base.name}-corridor", gt=gt), out,
               progress=False)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--per-family", type=int, default=12)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--split", default="val", choices=("val", "test"),
                    help="the variants are choices: scored on val (default)")
    ap.add_argument("--iterations", type=int, default=evaluate.EvalConfig.iterations)
    ap.add_argument("--out", default="experiments/results")
    a = ap.parse_args()

    run = dataclasses.replace(train_loop.RUN_PRESETS["small"], steps=a.steps,
                              eval_every=a.steps, save_every=a.steps, figure_every=a.steps)
    sets = eval_suite.dataset_sets(a.data, a.per_family, a.split)
    cat = lambda k: np.concatenate([getattr(s, k) for s in sets.values()])  # noqa: E731
    occ, start, goal, gt = cat("occ"), cat("start"), cat("goal"), cat("oracle")
    ecfg = evaluate.EvalConfig(seeds=a.seeds, iterations=a.iterations)
    key = jax.random.key(0)
    k_pred, k_plan = jax.random.split(key)
    opt = evaluate.optimal_costs(occ, start, goal)
    base = evaluate.planning_runs(occ, start, goal, None, opt, "rrt_star", ecfg, k_plan)
    s = train.PRESETS["small"].size
    occ_m = occ if occ.shape[-1] == s else None
    assert occ_m is not None, "the ablation expects the dataset at the model's resolution"
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, (m_over, h_over, gt_kind) in VARIANTS.items():
            d_dir = Path(a.data) if gt_kind == "rrt50" else (
                tmp / "corridor" if (tmp / "corridor").exists()
                else corridor_dataset(Path(a.data), tmp / "corridor"))
            model = dataclasses.replace(train.PRESETS["small"], **m_over)
            hyper = dataclasses.replace(train.HYPER_PRESETS["small"], **h_over)
            res = train_loop.fit(run, model, hyper, d_dir, tmp / name.replace(" ", "_"),
                                 progress=False)
            h = infer.predict(res["state"], occ_m, start, goal, k_pred,
                                 disk_radius=run.disk_radius)[-1]
            met = evaluate.heuristic_metrics(h, occ_m, start, goal, gt, ecfg.threshold)
            hr = evaluate.planning_runs(occ, start, goal, h, opt, "hrrt_star", ecfg, k_plan)
            rows[name] = dict(
                heuristic=met.mean(), safe_and_connected=met.mean().safe_and_connected,
                first_solution_speedup=evaluate.speedup(base.first_iter, hr.first_iter,
                                                        key, ecfg.iterations),
                near_optimal_speedup=evaluate.speedup(base.near_optimal, hr.near_optimal, key,
                                                      ecfg.iterations),
                samples_per_s=res["samples_per_s"])
            print(name, rows[name]["heuristic"].iou, rows[name]["near_optimal_speedup"])
    summ = to_json(dict(steps=a.steps, problems=int(len(occ)), seeds=a.seeds, split=a.split,
                        iterations=a.iterations, variants=rows))
    out = Path(a.out)
    write_json_atomic(out / "ablations.json", summ)
    md = [f"Each variant trained {a.steps} steps (batch {run.batch_size}, seed 0) and scored "
          f"on {summ['problems']} {a.split} problems of every family ({a.seeds} seeds, "
          f"{a.iterations} iterations). IoU against the rrt50 ground truth.", "",
          "| variant | IoU | safe | connected | safe and connected | first-solution speedup | "
          "within-5 % speedup |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in summ["variants"].items():
        h = r["heuristic"]
        md.append(f"| {name} | {h['iou']:.3f} | {h['safe']:.2f} | {h['connected']:.2f} | "
                  f"{r['safe_and_connected']:.2f} | "
                  f"{eval_report.fmt_speedup(r['first_solution_speedup'])} | "
                  f"{eval_report.fmt_speedup(r['near_optimal_speedup'])} |")
    (out / "ablations.md").write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
