"""Which losses train the `small` model in the time a CPU gives it: the paper's against the options.

Each variant trains the small preset from the same seed on the same batches for ``--steps``
steps and is scored every ``--eval-every`` steps on the same held-out problems of the training
families (the training monitor's: the validation split, or the test split of a dataset without
one, small_v1): IoU of h_T > 0.5 with the ground truth, pixel BCE, and the share of
the heuristic on obstacles. The floor to beat is the IoU of "every free cell" with the ground
truth. Writes experiments/results/loss_choice.{json,md}.

    python experiments/loss_choice.py --data DATA_DIR [--steps 150]
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import tempfile
from pathlib import Path

import numpy as np

from rgm_jax import data, machine, train
from rgm_jax.io_utils import write_json_atomic
from rgm_jax.train import loop as train_loop

# name -> (saturating, Hyper overrides)
VARIANTS = {
    "paper (saturating G, GAN only)": (True, dict()),
    "non-saturating G, GAN only": (False, dict()),
    "non-saturating + pixel x10": (False, dict(pixel_weight=10.0)),
    "pixel only, lr_g 1e-3": (False, dict(adv_weight=0.0, pixel_weight=1.0, lr_g=1e-3)),
    "small preset: non-saturating + pixel x100, lr_g 1e-3": (False, dict(pixel_weight=100.0,
                                                                        lr_g=1e-3)),
}


def all_free_iou(d: dict, n: int) -> float:
    ev = train_loop._held_out(d, n, 2.0)
    free, gt = ev["map"][..., 0] < 0.5, ev["heuristic"][..., 0] > 0.5
    return float(((free & gt).sum((1, 2)) / np.maximum((free | gt).sum((1, 2)), 1)).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--eval-every", type=int, default=50)
    ap.add_argument("--out", default="experiments/results")
    a = ap.parse_args()

    base = train.PRESETS["small"]
    run = dataclasses.replace(train_loop.RUN_PRESETS["small"], steps=a.steps,
                              eval_every=a.eval_every, save_every=a.steps,
                              figure_every=a.steps)
    ds = data.open(a.data)
    # what the training monitor scores on
    held_out = "val" if "val" in ds.splits else "test"
    floor = all_free_iou(ds.load(held_out, families=ds.train_families), run.eval_problems)
    rows = {}
    for name, (sat, over) in VARIANTS.items():
        model = dataclasses.replace(base, saturating=sat)
        hyper = dataclasses.replace(train.Hyper(), **over)
        with tempfile.TemporaryDirectory() as tmp:
            res = train_loop.fit(run, model, hyper, a.data, Path(tmp) / "run", progress=False)
            recs = [json.loads(x) for x in (Path(tmp) / "run" / "metrics.jsonl").open()]
        evals = [r for r in recs if r["kind"] == "eval"]
        tr = [r for r in recs if r["kind"] == "train"]
        last = tr[-min(50, len(tr)):]
        rows[name] = dict(
            saturating=sat, hyper=over, samples_per_s=res["samples_per_s"],
            eval=[dict(step=r["step"], iou_T=r["iou_t"][-1], bce_T=r["bce_t"][-1],
                       on_obstacles_T=r["on_obstacles_t"][-1]) for r in evals],
            last50_train=dict(pixel=float(np.mean([r["pixel"] for r in last])),
                              d1_fake=float(np.mean([r["d1_fake"] for r in last])),
                              d2_fake=float(np.mean([r["d2_fake"] for r in last]))),
        )
        print(name, rows[name]["eval"][-1])
    out = dict(date=datetime.date.today().isoformat(), machine=machine.describe(),
               data=str(a.data), held_out=held_out, steps=a.steps, batch=run.batch_size,
               all_free_iou=floor, variants=rows)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    write_json_atomic(Path(a.out) / "loss_choice.json", out)
    md = [f"# Loss choice for `small` ({a.steps} steps, batch {run.batch_size}, seed 0)", "",
          f"`python experiments/loss_choice.py --data {a.data} --steps {a.steps}`", "",
          f"Held-out IoU of 'every free cell': **{floor:.3f}** (the floor to beat).", "",
          "| variant | " + " | ".join(f"IoU@{e['step']}" for e in next(iter(rows.values()))[
              "eval"]) + " | BCE | on obstacles | D1(fake) |",
          "| --- | " + " | ".join("---" for _ in next(iter(rows.values()))["eval"]) +
          " | --- | --- | --- |"]
    for name, r in rows.items():
        md.append(f"| {name} | " + " | ".join(f"{e['iou_T']:.3f}" for e in r["eval"]) +
                  f" | {r['eval'][-1]['bce_T']:.3f} | {r['eval'][-1]['on_obstacles_T']:.3f} | "
                  f"{r['last50_train']['d1_fake']:.3f} |")
    (Path(a.out) / "loss_choice.md").write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
