"""The recurrence at inference: each step's heuristic, in eval and in train-mode BatchNorm.

Two questions of issue 14, on the problems of one split (val: they are choices):

- Batch statistics. Eval mode normalises with the running averages; train mode with the
  batch's own statistics. A model whose running averages mix all T steps (one set for every
  step, as checkpoints before ``ModelConfig.step_stats`` have) loses IoU in eval mode; with
  per-step statistics eval mode should not be worse.
- T_infer. Running the generator for more steps than it was trained with (steps past T reuse
  step T's statistics and weights): does h keep improving, on mazes in particular?

For every checkpoint given: per step t = 1 .. T + ``--extra`` and per family, the mean IoU of
(h_t > 0.5) with (ground truth > 0.5), and the share of problems whose h_t > 0.5 joins start
and goal 4-connected (the maze goal's measure), in eval mode and (up to T) in train mode with
batches of ``--batch`` problems. Writes results/recurrence.{json,md}.

    python experiments/recurrence.py --checkpoint checkpoints/small --checkpoint RUN \\
        --data data/small_v2_corridor --split val
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import numpy as np

from rgm_jax import data, encodings, evaluate, machine, train
from rgm_jax.evaluate import suite as eval_suite
from rgm_jax.io_utils import to_json, write_json_atomic, write_text_atomic
from rgm_jax.models import sample_noise
from rgm_jax.train import checkpoint, infer


@jax.jit
def _train_mode(state: train.TrainState, map_m, state_q, key):
    """h [T, B, s, s, 1] normalised with the batch's own statistics (updates discarded)."""
    cfg = state.config
    z = sample_noise(key, map_m.shape[:3] + (1,), cfg.noise)
    (h, _), _ = train.generator(cfg).apply(
        {"params": state.g_params, "batch_stats": state.g_stats}, state_q, map_m, z,
        train=True, mutable=["batch_stats"])
    return h


def _scores(h_TxBxSxS, occ_model, s_model, g_model, oracle):
    gt = oracle > 0.5
    out = dict(iou=[], connected=[])
    for h in h_TxBxSxS:
        m = evaluate.heuristic_metrics(h, occ_model, s_model, g_model)
        out["iou"].append(float(np.mean(evaluate.iou(h > 0.5, gt))))
        out["connected"].append(float(np.mean(m.connected)))
    return out


def _recomputed(state, data_dir, n: int, batch_size: int, radius: float, key):
    """``state`` with its statistics re-estimated over ``n`` training batches of the size it
    trained with."""
    d = data.load(data_dir, "train")
    it = data.batches(d, jax.random.key(99), batch_size, disk_radius=radius)
    stacked = jax.tree.map(lambda *x: np.stack(x), *[next(it) for _ in range(n)])
    return train.recompute_stats(state, stacked, key)


def run_checkpoint(path: str, sets: dict, extra: int, batch: int, key, recompute: int = 0,
                   data_dir=None) -> dict:
    state, meta = checkpoint.load_spec(path)
    cfg, radius = state.config, checkpoint.disk_radius(meta)
    s = cfg.size
    names = list(sets)
    occ = np.concatenate([encodings.model_maps(sets[f].occ, s) for f in names])
    scale = np.concatenate([np.full(len(sets[f]), s / sets[f].occ.shape[-1]) for f in names])
    st = np.concatenate([sets[f].start for f in names]) * scale[:, None]
    gl = np.concatenate([sets[f].goal for f in names]) * scale[:, None]
    fam = np.concatenate([[f] * len(sets[f]) for f in names])
    # Train-mode statistics are the batch's: batches mix the families, as training's do.
    perm = np.random.default_rng(0).permutation(len(occ))
    occ, st, gl, fam = occ[perm], st[perm], gl[perm], fam[perm]
    h_ev = infer.predict(state, occ, st, gl, key, disk_radius=radius, batch=batch,
                         steps=cfg.T + extra)
    h_tr = []
    for i in range(0, len(occ), batch):
        sl = slice(i, i + batch)
        q = encodings.state_images(st[sl], gl[sl], s, radius)
        m = occ[sl, ..., None].astype(np.float32)
        h_tr.append(np.asarray(_train_mode(state, m, q, jax.random.fold_in(key, i)))[..., 0])
    h_tr = np.concatenate(h_tr, axis=1)
    h_rc = None
    if recompute and cfg.step_stats:
        bs = meta.get("run", {}).get("batch_size", 8)
        rc = _recomputed(state, data_dir, recompute, bs, radius, key)
        h_rc = infer.predict(rc, occ, st, gl, key, disk_radius=radius, batch=batch,
                             steps=cfg.T + extra)
    oracle = np.concatenate([sets[f].oracle for f in names])[perm]
    fams = {}
    for f in names:
        i = fam == f
        args = (occ[i], st[i], gl[i], oracle[i])
        fams[f] = dict(problems=int(i.sum()), eval=_scores(h_ev[:, i], *args),
                       train=_scores(h_tr[:, i], *args))
        if h_rc is not None:
            fams[f]["recomputed"] = _scores(h_rc[:, i], *args)
        print(path, f, fams[f]["eval"]["iou"], fams[f]["train"]["iou"])
    return dict(checkpoint=str(path), step=meta["step"], T=cfg.T, step_stats=cfg.step_stats,
                step_gru=cfg.step_gru, families=fams)


def markdown(summ: dict) -> str:
    md = [f"{summ['split']} split of `{summ['data']}`, {summ['per_family']} problems a family "
          f"(n per family below), batches of {summ['batch']} problems of mixed families. IoU of "
          "(h_t > 0.5) with the ground truth (> 0.5), mean over problems; *conn*: share of "
          "problems whose h_t > 0.5 joins start and goal 4-connected. Steps past T run with "
          "step T's statistics and weights (eval mode only).", ""]
    for r in summ["runs"]:
        n = max(r["T"] + summ["extra"], 1)
        md += [f"### `{r['checkpoint']}` (step {r['step']}, T = {r['T']}, per-step statistics "
               f"{r['step_stats']}, per-step GRU {r['step_gru']})", "",
               "| family | n | mode | " + " | ".join(f"IoU h_{t + 1}" for t in range(n))
               + " | conn h_T | conn h_last |",
               "| --- | --- | --- | " + " | ".join("---" for _ in range(n)) + " | --- | --- |"]
        for fam, f in r["families"].items():
            for mode in [m for m in ("eval", "recomputed", "train") if m in f]:
                iou = f[mode]["iou"] + [None] * (n - len(f[mode]["iou"]))
                c = f[mode]["connected"]
                md.append(f"| {fam} | {f['problems']} | {mode} | " + " | ".join(
                    "" if v is None else f"{v:.3f}" for v in iou)
                    + f" | {c[r['T'] - 1]:.2f} | {c[-1]:.2f} |")
        md.append("")
    md.append(f"Machine: {summ['machine']}.")
    return "\n".join(md) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", action="append", required=True,
                    help="a run or checkpoint directory (repeat for several)")
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="val", choices=("val", "test"))
    ap.add_argument("--per-family", type=int, default=128)
    ap.add_argument("--extra", type=int, default=3, help="steps past T to run in eval mode")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--out", default="experiments/results")
    ap.add_argument("--name", default="recurrence")
    ap.add_argument("--recompute", type=int, default=0,
                    help="also score eval mode with statistics recomputed over this many "
                         "training batches (train.recompute_stats; per-step models)")
    a = ap.parse_args()
    sets = eval_suite.dataset_sets(a.data, a.per_family, a.split)
    key = jax.random.key(0)
    runs = [run_checkpoint(c, sets, a.extra, a.batch, key, a.recompute, a.data)
            for c in a.checkpoint]
    summ = to_json(dict(data=str(a.data), split=a.split, per_family=a.per_family,
                        extra=a.extra, batch=a.batch, runs=runs, machine=machine.one_line()))
    out = Path(a.out)
    write_json_atomic(out / f"{a.name}.json", summ)
    write_text_atomic(out / f"{a.name}.md", markdown(summ))


if __name__ == "__main__":
    main()
